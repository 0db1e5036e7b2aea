cmake_minimum_required(VERSION 3.16)
project(stretchskin VERSION 0.1.0 LANGUAGES C CXX)

# libstretchskin: C11 decoder for stretchskin (.ssk) archives. See README.md.
option(SSK_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SSK_FUZZ "Build the libFuzzer target (needs clang)" OFF)
option(SSK_TESTS "Build the conformance runner" ON)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

include(GNUInstallDirs)
find_package(PkgConfig REQUIRED)
# The dependencies, found with pkg-config; cmake/stretchskinConfig.cmake.in finds the same four
# for users of the static library (their target names appear in the exported link interface).
pkg_check_modules(SSK_ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(SSK_MSGPACK REQUIRED IMPORTED_TARGET msgpack)
pkg_check_modules(SSK_ZLIB REQUIRED IMPORTED_TARGET zlib)
pkg_check_modules(SSK_DRACO REQUIRED IMPORTED_TARGET draco)

set(SSK_WARN -Wall -Wextra -Wshadow -Wno-unused-parameter)
if(SSK_SANITIZE OR SSK_FUZZ)
  set(SSK_SAN_FLAGS -fsanitize=address,undefined,float-cast-overflow,float-divide-by-zero
    -fno-sanitize-recover=undefined,float-cast-overflow,float-divide-by-zero -fno-omit-frame-pointer)
  add_compile_options(${SSK_SAN_FLAGS})
  add_link_options(${SSK_SAN_FLAGS})
endif()

add_library(stretchskin
  src/reader.c src/zstd.c src/meta.c src/bindpose.cpp src/bones.c src/skin.c
  src/stream.c src/residual.c src/groups.c src/motion.c src/skinning.c src/archive.c)
target_include_directories(stretchskin PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_options(stretchskin PRIVATE ${SSK_WARN})
# -D_FILE_OFFSET_BITS=64: fseeko over 2 GiB on 32-bit hosts; _POSIX_C_SOURCE for fseeko/fileno
target_compile_definitions(stretchskin PRIVATE _FILE_OFFSET_BITS=64 _POSIX_C_SOURCE=200809L)
target_link_libraries(stretchskin PRIVATE PkgConfig::SSK_ZSTD PkgConfig::SSK_MSGPACK PkgConfig::SSK_ZLIB
  PkgConfig::SSK_DRACO m)
if(NOT BUILD_SHARED_LIBS)
  # the static library holds the C++ Draco shim: C programs linking it need the C++ runtime
  target_link_libraries(stretchskin INTERFACE stdc++)
endif()
set_target_properties(stretchskin PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION 0
  PUBLIC_HEADER include/stretchskin.h)
if(BUILD_SHARED_LIBS AND CMAKE_SYSTEM_NAME STREQUAL "Linux")
  target_link_options(stretchskin PRIVATE "-Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/cmake/stretchskin.map")
endif()

add_executable(ssk-decode tools/ssk-decode.c)
target_link_libraries(ssk-decode PRIVATE stretchskin)
target_compile_options(ssk-decode PRIVATE ${SSK_WARN})
set_target_properties(ssk-decode PROPERTIES LINKER_LANGUAGE CXX)
# the batch decoder of tools/difffuzz.py, with the fuzz limits of tests/fuzz_limits.h
add_executable(ssk-batch tools/ssk-batch.c)
target_include_directories(ssk-batch PRIVATE tests)
target_link_libraries(ssk-batch PRIVATE stretchskin)
target_compile_options(ssk-batch PRIVATE ${SSK_WARN})
set_target_properties(ssk-batch PROPERTIES LINKER_LANGUAGE CXX)

if(SSK_TESTS)
  enable_testing()
  add_executable(ssk-conformance tests/conformance.c)
  target_link_libraries(ssk-conformance PRIVATE stretchskin m)
  set_target_properties(ssk-conformance PROPERTIES LINKER_LANGUAGE CXX)
  add_test(NAME conformance
    COMMAND ssk-conformance ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/vectors)
  add_executable(ssk-meta-keys tests/meta_keys.c)
  target_link_libraries(ssk-meta-keys PRIVATE stretchskin PkgConfig::SSK_ZLIB)
  set_target_properties(ssk-meta-keys PROPERTIES LINKER_LANGUAGE CXX)
  add_test(NAME meta_keys
    COMMAND ssk-meta-keys ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/vectors)
  add_executable(ssk-residual-test tests/residual_test.c)
  target_link_libraries(ssk-residual-test PRIVATE stretchskin PkgConfig::SSK_ZLIB PkgConfig::SSK_ZSTD m)
  set_target_properties(ssk-residual-test PROPERTIES LINKER_LANGUAGE CXX)
  add_test(NAME residual
    COMMAND ssk-residual-test ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/vectors ${CMAKE_CURRENT_BINARY_DIR})
endif()

add_executable(ssk-bench bench/bench.c)
target_link_libraries(ssk-bench PRIVATE stretchskin PkgConfig::SSK_ZSTD m)
set_target_properties(ssk-bench PROPERTIES LINKER_LANGUAGE CXX)

if(SSK_FUZZ)
  add_executable(ssk-fuzz fuzz/fuzz_decode.c)
  target_compile_options(ssk-fuzz PRIVATE -fsanitize=fuzzer)
  target_link_options(ssk-fuzz PRIVATE -fsanitize=fuzzer)
  target_link_libraries(ssk-fuzz PRIVATE stretchskin PkgConfig::SSK_ZLIB)
  set_target_properties(ssk-fuzz PROPERTIES LINKER_LANGUAGE CXX)
endif()

# install: library, header, CLI, pkg-config file, CMake package (find_package(stretchskin))
install(TARGETS stretchskin EXPORT stretchskinTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
  PUBLIC_HEADER DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS ssk-decode RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# stretchskin.pc, relocatable: prefix is found from the .pc file's own place (${pcfiledir})
# unless an install directory was given as an absolute path.
set(SSK_PC_DIR ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
if(IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}" OR IS_ABSOLUTE "${CMAKE_INSTALL_INCLUDEDIR}")
  set(SSK_PC_PREFIX "${CMAKE_INSTALL_PREFIX}")
  set(SSK_PC_LIBDIR "${CMAKE_INSTALL_FULL_LIBDIR}")
  set(SSK_PC_INCLUDEDIR "${CMAKE_INSTALL_FULL_INCLUDEDIR}")
else()
  file(RELATIVE_PATH SSK_PC_UP "/root/${SSK_PC_DIR}" "/root")
  string(REGEX REPLACE "/$" "" SSK_PC_UP "${SSK_PC_UP}")
  set(SSK_PC_PREFIX "\${pcfiledir}/${SSK_PC_UP}")
  set(SSK_PC_LIBDIR "\${prefix}/${CMAKE_INSTALL_LIBDIR}")
  set(SSK_PC_INCLUDEDIR "\${prefix}/${CMAKE_INSTALL_INCLUDEDIR}")
endif()
if(BUILD_SHARED_LIBS)
  set(SSK_PC_REQUIRES "Requires.private: libzstd msgpack zlib draco")
  set(SSK_PC_LIBS "-L\${libdir} -lstretchskin")
  set(SSK_PC_LIBS_PRIVATE "Libs.private: -lstdc++ -lm")
else()
  # only a static library is installed: plain `pkg-config --libs` must give everything it needs
  set(SSK_PC_REQUIRES "Requires: libzstd msgpack zlib draco")
  set(SSK_PC_LIBS "-L\${libdir} -lstretchskin -lstdc++ -lm")
  set(SSK_PC_LIBS_PRIVATE "")
endif()
configure_file(cmake/stretchskin.pc.in ${CMAKE_CURRENT_BINARY_DIR}/stretchskin.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/stretchskin.pc DESTINATION ${SSK_PC_DIR})

include(CMakePackageConfigHelpers)
set(SSK_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/stretchskin)
install(EXPORT stretchskinTargets NAMESPACE stretchskin:: DESTINATION ${SSK_CMAKE_DIR})
configure_package_config_file(cmake/stretchskinConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/stretchskinConfig.cmake INSTALL_DESTINATION ${SSK_CMAKE_DIR})
# 0.x: a minor version may change the API, so only the same major.minor is compatible
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/stretchskinConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/stretchskinConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/stretchskinConfigVersion.cmake DESTINATION ${SSK_CMAKE_DIR})

