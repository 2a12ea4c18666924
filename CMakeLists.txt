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
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined
                      -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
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

# libkimodo-export, the installed client library (shared and static): the client and the
# protocol code it needs, compiled again so that the static kxclient stays as the tests use it
set(KX_LIB_SRC ${KX_PROTO_SRC} client/kxclient.c client/npz_read.c)
add_library(kx_export_shared SHARED ${KX_LIB_SRC})
add_library(kx_export_static STATIC ${KX_LIB_SRC})
foreach(t kx_export_shared kx_export_static)
  target_include_directories(${t} PUBLIC ${CMAKE_SOURCE_DIR}/client ${CMAKE_SOURCE_DIR}/proto)
  target_link_libraries(${t} PUBLIC PkgConfig::CJSON PkgConfig::ZLIB m)
  set_target_properties(${t} PROPERTIES OUTPUT_NAME kimodo-export)
endforeach()
set_target_properties(kx_export_shared PROPERTIES
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
set_target_properties(kx_export_static PROPERTIES POSITION_INDEPENDENT_CODE ON)

# kimodo-exportd.8, written by the daemon itself from its settings table (--man)
add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/kimodo-exportd.8
  COMMAND ${CMAKE_COMMAND} -DEXE=$<TARGET_FILE:kimodo-exportd>
          -DOUT=${CMAKE_BINARY_DIR}/kimodo-exportd.8 -P ${CMAKE_SOURCE_DIR}/packaging/man.cmake
  DEPENDS kimodo-exportd ${CMAKE_SOURCE_DIR}/packaging/man.cmake
  COMMENT "Writing kimodo-exportd.8 from kimodo-exportd --man")
add_custom_target(kx_man ALL DEPENDS ${CMAKE_BINARY_DIR}/kimodo-exportd.8)

# ---- install ----------------------------------------------------------------------
# `cmake --install BUILD [--prefix P]`, and CPack's .deb (prefix /usr). The units, the
# sample config, sysusers.d and the .pc are written at install time by
# packaging/install.cmake, so the paths inside them follow the prefix actually installed to
# (a staged --prefix, /usr/local, or /usr with /etc for the package).
include(GNUInstallDirs)
install(TARGETS kimodo-exportd kimodo-export RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS kx_export_shared kx_export_static
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
# kxclient.h includes kxp.h (and cJSON's header, from libcjson-dev)
install(FILES client/kxclient.h proto/kxp.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/kimodo-export)
install(FILES ${CMAKE_BINARY_DIR}/kimodo-exportd.8 DESTINATION ${CMAKE_INSTALL_MANDIR}/man8)
install(CODE "set(KX_SOURCE_DIR \"${CMAKE_SOURCE_DIR}\")
  set(KX_BINARY_DIR \"${CMAKE_BINARY_DIR}\")
  set(KX_BINDIR \"${CMAKE_INSTALL_BINDIR}\")
  set(KX_LIBDIR \"${CMAKE_INSTALL_LIBDIR}\")
  set(KX_INCLUDEDIR \"${CMAKE_INSTALL_INCLUDEDIR}\")
  set(KX_VERSION \"${PROJECT_VERSION}\")")
install(SCRIPT packaging/install.cmake)

# ---- the .deb: `cpack -G DEB` in the build folder ------------------------------------
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME kimodo-exportd)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_VENDOR kimodo-exportd)
set(CPACK_PACKAGE_CONTACT "kimodo-exportd maintainers <kimodo-exportd@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
  "Kimodo motion export daemon (KXP1 to Kimodo NPZ, BVH, G1 MuJoCo CSV, AMASS NPZ)")
set(CPACK_PACKAGE_DESCRIPTION "kimodo-exportd receives motion batches over the KXP1 \
protocol and writes them as Kimodo NPZ, BVH, G1 MuJoCo CSV and AMASS NPZ files. The \
package has the daemon with its systemd units (socket activation, Type=notify), the \
kimodo-export command-line client, and libkimodo-export with its header and pkg-config file.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_RELEASE 1)
set(CPACK_DEBIAN_PACKAGE_SECTION net)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON) # libuv1, libcjson1, zlib1g, libsystemd0, libc6
# maintainer scripts (system user, enable/start when systemd runs) and the conffile
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
  ${CMAKE_SOURCE_DIR}/packaging/deb/postinst
  ${CMAKE_SOURCE_DIR}/packaging/deb/prerm
  ${CMAKE_SOURCE_DIR}/packaging/deb/postrm
  ${CMAKE_SOURCE_DIR}/packaging/deb/conffiles)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)

if(KX_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
