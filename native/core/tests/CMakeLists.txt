# Tests of the core: the ctypes test library and ctest programs.
