# The omm_axes OpenMM plugin: the principal-axis integrators inside OpenMM's own step.
#
# Built against the pip `openmm` wheel (headers in site-packages/OpenMM.libs/include, libOpenMM.so in
# OpenMM.libs/lib), normally by `pip install` of the project (setup.py); by hand:
#   cmake -S native -B build/native -DPython3_EXECUTABLE=.venv/bin/python && cmake --build build/native
#   cmake --install build/native --prefix omm_axes/_native
# Libraries:
#   OmmAxesPlugin           openmmapi (the integrator classes) and serialization (their XmlSerializer proxies)
#   OmmAxesPluginReference  platforms/reference: the kernels, registered on every ReferencePlatform (CPU too)
#   _omm_axes_native        the SWIG Python module, against OpenMM's own typemaps
cmake_minimum_required(VERSION 3.18)
project(OmmAxesPlugin LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)

# OpenMM from the wheel of the interpreter that builds the plugin (OPENMM_DIR overrides).
if(NOT OPENMM_DIR)
    execute_process(
        COMMAND ${Python3_EXECUTABLE} -c "import openmm, os; print(os.path.dirname(os.path.dirname(openmm.__file__)))"
        OUTPUT_VARIABLE OPENMM_SITE OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE OPENMM_FOUND_RESULT)
    if(NOT OPENMM_FOUND_RESULT EQUAL 0)
        message(FATAL_ERROR "the openmm Python package cannot be imported by ${Python3_EXECUTABLE}: pip install openmm")
    endif()
    set(OPENMM_DIR "${OPENMM_SITE}/OpenMM.libs")
endif()
execute_process(
    COMMAND ${Python3_EXECUTABLE} -c "import openmm; print(openmm.__version__)"
    OUTPUT_VARIABLE OPENMM_VERSION OUTPUT_STRIP_TRAILING_WHITESPACE)
find_library(OPENMM_LIBRARY OpenMM PATHS "${OPENMM_DIR}/lib" NO_DEFAULT_PATH REQUIRED)
set(OPENMM_INCLUDE_DIR "${OPENMM_DIR}/include")
if(NOT EXISTS "${OPENMM_INCLUDE_DIR}/OpenMM.h")
    message(FATAL_ERROR "no OpenMM headers in ${OPENMM_INCLUDE_DIR}")
endif()
message(STATUS "OpenMM ${OPENMM_VERSION}: ${OPENMM_LIBRARY}")

# libOpenMM.so is found where the wheel installs it: beside the package in site-packages ($ORIGIN is
# site-packages/omm_axes/_native), and in the wheel the plugin was built against (an editable install).
set(OMM_AXES_RPATH "\$ORIGIN/../../OpenMM.libs/lib;${OPENMM_DIR}/lib")
if(OMM_AXES_RUNTIME_OPENMM_LIB)
    list(APPEND OMM_AXES_RPATH "${OMM_AXES_RUNTIME_OPENMM_LIB}")
endif()
set(CMAKE_INSTALL_RPATH "${OMM_AXES_RPATH}")
set(CMAKE_BUILD_WITH_INSTALL_RPATH ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

set(OMM_AXES_WARNINGS -Wall -Wextra)

add_subdirectory(core)

# -- openmmapi and serialization ------------------------------------------------------------------
add_library(OmmAxesPlugin SHARED
    openmmapi/src/AxisIntegrator.cpp
    openmmapi/src/AxisThermostatIntegrators.cpp
    serialization/src/AxisIntegratorProxies.cpp
)
target_include_directories(OmmAxesPlugin PUBLIC
    ${CMAKE_CURRENT_SOURCE_DIR}/openmmapi/include
    ${CMAKE_CURRENT_SOURCE_DIR}/serialization/include)
# OpenMM's headers are not ours to keep free of warnings.
target_include_directories(OmmAxesPlugin SYSTEM PUBLIC ${OPENMM_INCLUDE_DIR})
target_link_libraries(OmmAxesPlugin PUBLIC ${OPENMM_LIBRARY} PRIVATE OmmAxesCore)
target_compile_options(OmmAxesPlugin PRIVATE ${OMM_AXES_WARNINGS})
target_compile_definitions(OmmAxesPlugin PRIVATE OMM_AXES_OPENMM_VERSION="${OPENMM_VERSION}")

# -- platforms/reference: the kernels of the Reference and CPU platforms -------------------------------
add_library(OmmAxesPluginReference SHARED
    platforms/reference/src/ReferenceAxisKernelFactory.cpp
    platforms/reference/src/ReferenceAxisKernels.cpp
    platforms/reference/src/ReferencePaperStepper.cpp
)
target_include_directories(OmmAxesPluginReference PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/platforms/reference/include)
target_link_libraries(OmmAxesPluginReference PRIVATE OmmAxesPlugin OmmAxesCore)
target_compile_options(OmmAxesPluginReference PRIVATE ${OMM_AXES_WARNINGS} -ffp-contract=off)
set_target_properties(OmmAxesPluginReference PROPERTIES INSTALL_RPATH "\$ORIGIN;${OMM_AXES_RPATH}")

# -- the SWIG Python module -------------------------------------------------------------------------
find_program(SWIG_EXECUTABLE swig REQUIRED)
set(SWIG_SOURCE ${CMAKE_CURRENT_SOURCE_DIR}/python/omm_axes_native.i)
set(SWIG_WRAPPER ${CMAKE_CURRENT_BINARY_DIR}/omm_axes_nativePYTHON_wrap.cxx)
add_custom_command(
    OUTPUT ${SWIG_WRAPPER} ${CMAKE_CURRENT_BINARY_DIR}/omm_axes_native.py
    COMMAND ${SWIG_EXECUTABLE} -python -c++ -doxygen -I${OPENMM_INCLUDE_DIR} -I${CMAKE_CURRENT_SOURCE_DIR}/openmmapi/include
            -outdir ${CMAKE_CURRENT_BINARY_DIR} -o ${SWIG_WRAPPER} ${SWIG_SOURCE}
    DEPENDS ${SWIG_SOURCE} openmmapi/include/omm_axes/AxisIntegrator.h
            openmmapi/include/omm_axes/AxisThermostatIntegrators.h
    COMMENT "SWIG: omm_axes_native")
Python3_add_library(_omm_axes_native MODULE ${SWIG_WRAPPER})
target_link_libraries(_omm_axes_native PRIVATE OmmAxesPlugin)
target_include_directories(_omm_axes_native SYSTEM PRIVATE ${Python3_NumPy_INCLUDE_DIRS})
# SWIG's generated code trips -Wextra; it is not ours to fix.
target_compile_options(_omm_axes_native PRIVATE -w)
target_compile_definitions(_omm_axes_native PRIVATE OMM_AXES_SWIG_OPENMM_VERSION="${OPENMM_VERSION}")
set_target_properties(_omm_axes_native PROPERTIES INSTALL_RPATH "\$ORIGIN;${OMM_AXES_RPATH}")

install(TARGETS OmmAxesPlugin OmmAxesPluginReference _omm_axes_native LIBRARY DESTINATION .)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/omm_axes_native.py DESTINATION .)
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/build_info.txt "${OPENMM_VERSION}\n")
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/build_info.txt DESTINATION .)
