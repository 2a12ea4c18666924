cmake_minimum_required(VERSION 3.18)
project(kimodo_exportd VERSION 0.1.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS ON) # POSIX/GNU APIs (renameat2, openat2 constants)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(KX_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(KX_BUILD_TESTS "Build the test suite" ON)
option(KX_FUZZ "Build the libFuzzer targets in tests/fuzz (clang only)" OFF)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

add_compile_options(-Wall -Wextra -Werror -D_GNU_SOURCE)
if(KX_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(KX_FUZZ)
  # coverage instrumentation for everything; the fuzz targets add the libFuzzer main
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBUV REQUIRED IMPORTED_TARGET libuv)
pkg_check_modules(CJSON REQUIRED IMPORTED_TARGET libcjson)
pkg_check_modules(ZLIB REQUIRED IMPORTED_TARGET zlib)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd) # sd_notify, sd_listen_fds
find_package(Threads REQUIRED)

# proto: KXP1 frames, requests, replies (daemon and client)
file(GLOB KX_PROTO_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/proto/*.c)
add_library(kxproto STATIC ${KX_PROTO_SRC})
target_include_directories(kxproto PUBLIC ${CMAKE_SOURCE_DIR}/proto)
target_link_libraries(kxproto PUBLIC PkgConfig::CJSON m) # request.c uses floor()
set_target_properties(kxproto PROPERTIES POSITION_INDEPENDENT_CODE ON)

# core: skeleton math, normalisation, exporters, paths, the job (no sockets)
file(GLOB KX_CORE_SRC CONFIGURE_DEPENDS
  ${CMAKE_SOURCE_DIR}/daemon/motion/*.c
  ${CMAKE_SOURCE_DIR}/daemon/export/*.c)
add_library(kxcore STATIC ${KX_CORE_SRC} daemon/paths.c daemon/job.c)
target_include_directories(kxcore PUBLIC
  ${CMAKE_SOURCE_DIR}/daemon ${CMAKE_SOURCE_DIR}/daemon/motion ${CMAKE_SOURCE_DIR}/daemon/export)
target_link_libraries(kxcore PUBLIC kxproto PkgConfig::ZLIB PkgConfig::CJSON m)

# the daemon: every other daemon/*.c (event loop, connections, worker pool, settings,
# systemd integration)
file(GLOB KX_DAEMON_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/daemon/*.c)
list(REMOVE_ITEM KX_DAEMON_SRC ${CMAKE_SOURCE_DIR}/daemon/paths.c ${CMAKE_SOURCE_DIR}/daemon/job.c)
add_executable(kimodo-exportd ${KX_DAEMON_SRC})
target_link_libraries(kimodo-exportd PRIVATE
  kxcore PkgConfig::LIBUV PkgConfig::SYSTEMD Threads::Threads)

# client library and CLI
add_library(kxclient STATIC client/kxclient.c client/npz_read.c)
target_include_directories(kxclient PUBLIC ${CMAKE_SOURCE_DIR}/client)
target_link_libraries(kxclient PUBLIC kxproto PkgConfig::ZLIB PkgConfig::CJSON)
add_executable(kimodo-export client/cli.c)
target_link_libraries(kimodo-export PRIVATE kxclient)

if(KX_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
