# Tests of the core: the C interface the Python comparison drives with ctypes, and the ctest programs.
add_library(omm_axes_core_testlib SHARED CoreTestLibrary.cpp)
target_link_libraries(omm_axes_core_testlib PRIVATE OmmAxesCore)
target_compile_options(omm_axes_core_testlib PRIVATE -Wall -Wextra -Wpedantic -ffp-contract=off)

foreach(name TestSplittingPhysics TestPaperScheme)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}.cpp)
        add_executable(${name} ${name}.cpp)
        target_link_libraries(${name} PRIVATE OmmAxesCore)
        target_compile_options(${name} PRIVATE -Wall -Wextra -Wpedantic)
        add_test(NAME ${name} COMMAND ${name})
    endif()
endforeach()
