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
# Warnings are errors only when asked (scripts/test.sh and CI do): a user's or a packager's
# build with other flags or a newer compiler must not fail on a new warning.
option(KX_WERROR "Treat compiler warnings as errors" OFF)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

add_compile_options(-Wall -Wextra -D_GNU_SOURCE)
if(KX_WERROR)
  add_compile_options(-Werror)
endif()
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
# CRC-32: libdeflate's (FBX's deflate, reading NPZs) is 3.9x zlib's on this machine (1 MiB: 97 vs 379 us)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
# and the NPZ writer's is ISA-L's, 4x libdeflate's where the CPU has VPCLMULQDQ (974 KB: 16 vs 65 us)
pkg_check_modules(ISAL REQUIRED IMPORTED_TARGET libisal)
# BVH angles: SLEEF's deterministic vector atan2 (daemon/engine/motion/atan2v.h)
pkg_check_modules(SLEEF REQUIRED IMPORTED_TARGET sleef)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd) # sd_notify, sd_listen_fds
pkg_check_modules(LAPACK REQUIRED IMPORTED_TARGET lapack) # banded solve of the root smoother
# the S3 store: libcurl (SigV4), OpenSSL's SHA-256 for payload hashes, libxml2 for S3's XML
pkg_check_modules(CURL REQUIRED IMPORTED_TARGET libcurl)
pkg_check_modules(CRYPTO REQUIRED IMPORTED_TARGET libcrypto)
# TLS on the daemon's TCP listeners (daemon/tls*.c) and in the client (client/kxclient_tls.c)
pkg_check_modules(SSL REQUIRED IMPORTED_TARGET libssl)
pkg_check_modules(LIBXML2 REQUIRED IMPORTED_TARGET libxml-2.0)
pkg_check_modules(MHD REQUIRED IMPORTED_TARGET libmicrohttpd)  # GET /metrics (--metrics)
find_package(Threads REQUIRED)

# The layers, each depending only on those above it:
#   kxcommon  proto/common: error codes, dtype names (everyone)
#   kxcore    the export engine: daemon/engine/{motion,export,import,store,job}; no sockets, no
#             protocol JSON
#   kxproto   proto: KXP1 frames, replies, tokens (daemon and client)
#   kxservice daemon/*.c: requests, the event loop, connections, the pool, settings, systemd
#   kxclient  client/ (but cli.c, convert*.c): the blocking client library
file(GLOB KX_COMMON_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/proto/common/*.c)
add_library(kxcommon STATIC ${KX_COMMON_SRC})
# headers by their path under proto/: "common/kx_error.h"
target_include_directories(kxcommon PUBLIC ${CMAKE_SOURCE_DIR}/proto)
target_link_libraries(kxcommon PRIVATE PkgConfig::CJSON # jsondoc.c: file JSON (glTF)
                      PUBLIC ${CMAKE_DL_LIBS})           # module.c: the optional modules
set_target_properties(kxcommon PROPERTIES POSITION_INDEPENDENT_CODE ON)

# the engine's one include root is daemon/engine: "export/formats.h", "store/store.h"
set(KX_ENGINE_DIRS motion export import store job)
set(KX_ENGINE_SRC)
foreach(d ${KX_ENGINE_DIRS})
  file(GLOB src CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/daemon/engine/${d}/*.c)
  list(APPEND KX_ENGINE_SRC ${src})
endforeach()
# the S3 store's code that needs libcurl, libxml2 and libcrypto (store/s3_module.h): linked
# into the daemon and the tests (kxcore), loaded by kimodo-export only for an s3:// path
set(KX_S3_DIR ${CMAKE_SOURCE_DIR}/daemon/engine/store)
set(KX_S3_SRC ${KX_S3_DIR}/s3.c ${KX_S3_DIR}/s3_get.c ${KX_S3_DIR}/s3_http.c
              ${KX_S3_DIR}/s3_list.c ${KX_S3_DIR}/s3_lock.c ${KX_S3_DIR}/s3_sign.c
              ${KX_S3_DIR}/s3_xml.c)
list(REMOVE_ITEM KX_ENGINE_SRC ${KX_S3_SRC} ${KX_S3_DIR}/s3_module.c ${KX_S3_DIR}/s3_module_api.c)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|i.86")
  # the files with 256-bit code, called only where the CPU has AVX (simd.h)
  set_source_files_properties(${CMAKE_SOURCE_DIR}/daemon/engine/motion/atan2v_avx.c
                              ${CMAKE_SOURCE_DIR}/daemon/engine/motion/kinematics_avx.c
                              ${CMAKE_SOURCE_DIR}/daemon/engine/motion/smooth_root_avx.c
                              ${CMAKE_SOURCE_DIR}/daemon/engine/motion/sincosv_avx.c
                              ${CMAKE_SOURCE_DIR}/daemon/engine/export/bvh_kimodo_avx.c
                              PROPERTIES COMPILE_OPTIONS "-mavx")
  # the files with 512-bit code, called only where the CPU has what simd.h's kx_simd_avx512
  # checks; no FMA contraction (the scalar code's roundings)
  set_source_files_properties(${CMAKE_SOURCE_DIR}/daemon/engine/export/numfmt_avx512.c
                              ${CMAKE_SOURCE_DIR}/daemon/engine/export/bvh_kimodo_avx512.c
                              ${CMAKE_SOURCE_DIR}/daemon/engine/motion/atan2v_avx512.c
                              PROPERTIES COMPILE_OPTIONS
                              "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx512cd;-mavx512vbmi;-mavx512vbmi2;-ffp-contract=off")
endif()
add_library(kxengine_deps INTERFACE)
target_include_directories(kxengine_deps INTERFACE ${CMAKE_SOURCE_DIR}/daemon/engine)
target_link_libraries(kxengine_deps INTERFACE kxcommon PkgConfig::ZLIB PkgConfig::LIBDEFLATE
                      PkgConfig::ISAL PkgConfig::SLEEF PkgConfig::LAPACK Threads::Threads m)
add_library(kxengine OBJECT ${KX_ENGINE_SRC}) # compiled once for kxcore and kxcore_nos3
target_link_libraries(kxengine PUBLIC kxengine_deps)
target_compile_definitions(kxengine PRIVATE KX_ENGINE_VERSION="${PROJECT_VERSION}")
add_library(kxcore STATIC $<TARGET_OBJECTS:kxengine> ${KX_S3_SRC})
target_link_libraries(kxcore PUBLIC kxengine_deps PkgConfig::CURL PkgConfig::CRYPTO
                      PkgConfig::LIBXML2)

# kimodo-export's engine: the S3 entry points load the module on first use
include(GNUInstallDirs)
# where kimodo-export finds an installed module (common/module.h): absolute, or relative to
# the program's folder, so that a staged prefix finds its own
function(kx_module_path var name)
  if(IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}" OR IS_ABSOLUTE "${CMAKE_INSTALL_BINDIR}")
    set(p ${CMAKE_INSTALL_FULL_LIBDIR}/kimodo-export/${name})
  else()
    file(RELATIVE_PATH p /p/${CMAKE_INSTALL_BINDIR} /p/${CMAKE_INSTALL_LIBDIR}/kimodo-export/${name})
  endif()
  set(${var} ${p} PARENT_SCOPE)
endfunction()
# a module: hidden symbols but its one table (packaging/<name>.map), beside the other
function(kx_module target name)
  set_target_properties(${target} PROPERTIES PREFIX "" OUTPUT_NAME ${name}
    C_VISIBILITY_PRESET hidden
    LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib/kimodo-export
    LINK_DEPENDS ${CMAKE_SOURCE_DIR}/packaging/${name}.map)
  target_link_options(${target} PRIVATE -Wl,--as-needed
    -Wl,--version-script=${CMAKE_SOURCE_DIR}/packaging/${name}.map)
  if(NOT KX_SANITIZE AND NOT KX_FUZZ) # the sanitizers' runtime is the program's
    target_link_options(${target} PRIVATE -Wl,--no-undefined)
  endif()
endfunction()
kx_module_path(KX_S3_MODULE_PATH kimodo-export-s3.so)
add_library(kxcore_nos3 STATIC $<TARGET_OBJECTS:kxengine> ${KX_S3_DIR}/s3_module.c)
target_link_libraries(kxcore_nos3 PUBLIC kxengine_deps ${CMAKE_DL_LIBS})
target_compile_definitions(kxcore_nos3 PRIVATE KX_S3_MODULE_PATH="${KX_S3_MODULE_PATH}")
# the module: s3*.c and the engine and common code they call, one exported symbol
add_library(kx_s3_module MODULE ${KX_S3_SRC} ${KX_S3_DIR}/s3_module_api.c
            ${KX_S3_DIR}/s3_config.c ${KX_S3_DIR}/key_stripes.c)
target_link_libraries(kx_s3_module PRIVATE kxengine_deps PkgConfig::CURL PkgConfig::CRYPTO
                      PkgConfig::LIBXML2)
kx_module(kx_s3_module kimodo-export-s3)

file(GLOB KX_PROTO_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/proto/*.c)
add_library(kxproto STATIC ${KX_PROTO_SRC})
target_include_directories(kxproto PUBLIC ${CMAKE_SOURCE_DIR}/proto)
target_link_libraries(kxproto PUBLIC kxcommon PkgConfig::CJSON m)
set_target_properties(kxproto PROPERTIES POSITION_INDEPENDENT_CODE ON)

file(GLOB KX_SERVICE_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/daemon/*.c)
list(FILTER KX_SERVICE_SRC EXCLUDE REGEX "/main\\.c$")
add_library(kxservice STATIC ${KX_SERVICE_SRC})
target_include_directories(kxservice PUBLIC ${CMAKE_SOURCE_DIR}/daemon)
target_link_libraries(kxservice PUBLIC
  kxcore kxproto PkgConfig::CJSON PkgConfig::LIBUV PkgConfig::SYSTEMD PkgConfig::MHD
  PkgConfig::SSL PkgConfig::CRYPTO Threads::Threads)
add_executable(kimodo-exportd daemon/main.c)
target_link_libraries(kimodo-exportd PRIVATE kxservice)

# client library and CLI (the CLI reads motion files with the engine's importers)
set(KX_CLIENT_SRC client/kxclient.c client/kxclient_tls.c client/export_header.c
                  client/reply_parse.c client/json_text.c)
add_library(kxclient STATIC ${KX_CLIENT_SRC})
target_include_directories(kxclient PUBLIC ${CMAKE_SOURCE_DIR}/client)
target_link_libraries(kxclient PUBLIC kxproto PkgConfig::CJSON PkgConfig::SSL PkgConfig::CRYPTO)
# kimodo-export's client: the TLS calls load kimodo-export-tls.so on first use
# (client/kxclient_tls_module.h), so OpenSSL is not loaded by every start
kx_module_path(KX_TLS_MODULE_PATH kimodo-export-tls.so)
set(KX_CLIENT_NOTLS_SRC ${KX_CLIENT_SRC})
list(REMOVE_ITEM KX_CLIENT_NOTLS_SRC client/kxclient_tls.c)
add_library(kxclient_notls STATIC ${KX_CLIENT_NOTLS_SRC} client/kxclient_tls_load.c)
target_include_directories(kxclient_notls PUBLIC ${CMAKE_SOURCE_DIR}/client)
target_link_libraries(kxclient_notls PUBLIC kxproto PkgConfig::CJSON)
target_compile_definitions(kxclient_notls PRIVATE KX_TLS_MODULE_PATH="${KX_TLS_MODULE_PATH}")
add_library(kx_tls_module MODULE client/kxclient_tls.c client/kxclient_tls_api.c)
target_include_directories(kx_tls_module PRIVATE ${CMAKE_SOURCE_DIR}/client)
target_link_libraries(kx_tls_module PRIVATE kxcommon PkgConfig::SSL PkgConfig::CRYPTO)
kx_module(kx_tls_module kimodo-export-tls)
add_executable(kimodo-export client/cli.c client/cli_args.c client/cli_connect.c
               client/cli_usage.c client/convert.c client/convert_heap.c
               client/convert_s3.c client/convert_walk.c client/format_flags.c
               client/import_flags.c
               client/list_options.c client/progress.c client/push_each.c client/push_batch.c)
target_link_libraries(kimodo-export PRIVATE kxclient_notls kxcore_nos3)
add_dependencies(kimodo-export kx_s3_module kx_tls_module)

# libkimodo-export, the installed client library (shared and static): the client, the
# protocol code it needs and the error codes, compiled again so that the static kxclient
# stays as the tests use it. Its users see only kxclient.h, kx_error.h and kx_dtype.h, so
# cJSON and OpenSSL are private dependencies (packaging/kimodo-export.pc.in).
set(KX_LIB_SRC ${KX_COMMON_SRC} ${KX_PROTO_SRC} ${KX_CLIENT_SRC})
add_library(kx_export_shared SHARED ${KX_LIB_SRC})
add_library(kx_export_static STATIC ${KX_LIB_SRC})
foreach(t kx_export_shared kx_export_static)
  target_include_directories(${t} PUBLIC ${CMAKE_SOURCE_DIR}/client ${CMAKE_SOURCE_DIR}/proto)
  target_link_libraries(${t} PRIVATE PkgConfig::CJSON PkgConfig::SSL PkgConfig::CRYPTO m)
  set_target_properties(${t} PROPERTIES OUTPUT_NAME kimodo-export)
endforeach()
set_target_properties(kx_export_shared PROPERTIES
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  LINK_DEPENDS ${CMAKE_SOURCE_DIR}/packaging/libkimodo-export.map)
target_link_options(kx_export_shared PRIVATE
  -Wl,--version-script=${CMAKE_SOURCE_DIR}/packaging/libkimodo-export.map)
set_target_properties(kx_export_static PROPERTIES POSITION_INDEPENDENT_CODE ON)

# kimodo-exportd.8, written by the daemon itself from its settings table (--man)
add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/kimodo-exportd.8
  COMMAND ${CMAKE_COMMAND} -DEXE=$<TARGET_FILE:kimodo-exportd>
          -DOUT=${CMAKE_BINARY_DIR}/kimodo-exportd.8 -P ${CMAKE_SOURCE_DIR}/packaging/man.cmake
  DEPENDS kimodo-exportd ${CMAKE_SOURCE_DIR}/packaging/man.cmake
  COMMENT "Writing kimodo-exportd.8 from kimodo-exportd --man")
# kimodo-export.1, written by the CLI from its --help texts (--man)
add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/kimodo-export.1
  COMMAND ${CMAKE_COMMAND} -DEXE=$<TARGET_FILE:kimodo-export>
          -DOUT=${CMAKE_BINARY_DIR}/kimodo-export.1 -P ${CMAKE_SOURCE_DIR}/packaging/man.cmake
  DEPENDS kimodo-export ${CMAKE_SOURCE_DIR}/packaging/man.cmake
  COMMENT "Writing kimodo-export.1 from kimodo-export --man")
add_custom_target(kx_man ALL DEPENDS ${CMAKE_BINARY_DIR}/kimodo-exportd.8
                                     ${CMAKE_BINARY_DIR}/kimodo-export.1)

# ---- install ----------------------------------------------------------------------
# `cmake --install BUILD [--prefix P]`, and CPack's .deb (prefix /usr). The units, the
# sample config, sysusers.d and the .pc are written at install time by
# packaging/install.cmake, so the paths inside them follow the prefix actually installed to
# (a staged --prefix, /usr/local, or /usr with /etc for the package).
install(TARGETS kimodo-exportd kimodo-export RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS kx_s3_module kx_tls_module LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/kimodo-export)
install(TARGETS kx_export_shared kx_export_static
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
# the public API: kxclient.h and the two headers it includes (no kxp.h, no cJSON)
install(FILES client/kxclient.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/kimodo-export)
install(FILES proto/common/kx_error.h proto/common/kx_dtype.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/kimodo-export/common)
install(FILES ${CMAKE_BINARY_DIR}/kimodo-exportd.8 DESTINATION ${CMAKE_INSTALL_MANDIR}/man8)
install(FILES ${CMAKE_BINARY_DIR}/kimodo-export.1 DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
install(FILES packaging/completion/kimodo-export packaging/completion/kimodo-exportd
  DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions)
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
# the format lists here are held to the format table by tests/integration/test_option_tables.py
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
  "Kimodo motion export daemon (KXP1 to Kimodo NPZ, BVH, G1 MuJoCo CSV, G1 TRACKER NPZ, AMASS NPZ, GLB, FBX)")
set(CPACK_PACKAGE_DESCRIPTION "kimodo-exportd receives motion batches over the KXP1 \
protocol and writes them as Kimodo NPZ, BVH, G1 MuJoCo CSV, G1 TRACKER NPZ (the motion \
file of mjlab's tracking task), AMASS NPZ, glTF binary (GLB) \
and binary FBX files. The \
package has the daemon with its systemd units (socket activation, Type=notify), the \
kimodo-export command-line client, and libkimodo-export with its header and pkg-config file.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_RELEASE 1)
set(CPACK_DEBIAN_PACKAGE_SECTION net)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON) # libuv1, libcjson1, zlib1g, libsystemd0, libmicrohttpd12, libc6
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
