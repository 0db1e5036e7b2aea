# A C-only consumer of an installed libstretchskin through find_package (install_test.sh).
cmake_minimum_required(VERSION 3.16)
project(ssk_install_test LANGUAGES C)
find_package(stretchskin 0.1 REQUIRED)
add_executable(decode_minimal decode_minimal.c)
target_link_libraries(decode_minimal PRIVATE stretchskin::stretchskin m)
