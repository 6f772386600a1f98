# The numerical core of the omm_axes plugin: rigid-body steps with no OpenMM dependency.
# Used by the plugin with add_subdirectory(core); builds standalone for its tests:
#   cmake -S native/core -B build && cmake --build build && ctest --test-dir build
cmake_minimum_required(VERSION 3.16)
project(OmmAxesCore LANGUAGES CXX)

if(NOT CMAKE_CXX_STANDARD)
    set(CMAKE_CXX_STANDARD 17)
endif()
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release)
endif()

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
    set(OMM_AXES_CORE_STANDALONE ON)
else()
    set(OMM_AXES_CORE_STANDALONE OFF)
endif()
option(OMM_AXES_CORE_TESTS "Build the core's test library and ctest tests" ${OMM_AXES_CORE_STANDALONE})

set(OMM_AXES_CORE_SOURCES
    src/BodyData.cpp
    src/BodySteps.cpp
    src/BodyThermostats.cpp
    src/PaperScheme.cpp
)
add_library(OmmAxesCore STATIC ${OMM_AXES_CORE_SOURCES})
target_include_directories(OmmAxesCore PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
set_target_properties(OmmAxesCore PROPERTIES POSITION_INDEPENDENT_CODE ON)
# No -ffast-math: the results must agree with the Python core to round-off and be reproducible.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(OmmAxesCore PRIVATE -Wall -Wextra -Wpedantic -ffp-contract=off)
endif()

if(OMM_AXES_CORE_TESTS)
    enable_testing()
    add_subdirectory(tests)
endif()
