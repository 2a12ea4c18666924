pkg_check_modules(CMOCKA REQUIRED IMPORTED_TARGET cmocka)

set(KX_TEST_ENV
  "KX_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data"
  "KX_BIN=${CMAKE_BINARY_DIR}/bin"
  "KX_SOURCE=${CMAKE_SOURCE_DIR}"
  "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1"
  "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")

# unit/: one cmocka program per module, test_<module>.c, in the folder that mirrors its
# source. Each folder's programs link their layer's library and what it depends on, nothing
# above it, so a test (or the library) reaching up a layer fails to build:
#   unit/engine/<dir>/  kxcore (daemon/engine/<dir>; brings kxcommon)
#   unit/common/        kxcommon (proto/common)
#   unit/proto/         kxproto (proto; brings kxcommon)
#   unit/service/       kxservice (daemon; brings kxcore, kxproto)
#   unit/client/        kxclient (client; brings kxproto)
#   unit/wire/          kxservice and kxclient: the client's requests through the daemon's parser
# Besides: cmocka, cJSON (the tests read JSON data and glTF with it), and kxtest_fs
# (unit/fsutil.c: plain POSIX file-system helpers, no project code).
add_library(kxtest_fs STATIC unit/fsutil.c)
target_link_libraries(kxtest_fs PUBLIC PkgConfig::CMOCKA)
target_include_directories(kxtest_fs PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/unit)
set(KX_UNIT_LAYERS
  "engine/motion:kxcore" "engine/export:kxcore" "engine/import:kxcore" "engine/store:kxcore"
  "engine/job:kxcore" "common:kxcommon" "proto:kxproto" "service:kxservice" "client:kxclient"
  "wire:kxservice,kxclient")
foreach(layer ${KX_UNIT_LAYERS})
  string(REPLACE ":" ";" layer ${layer})
  list(GET layer 0 dir)
  list(GET layer 1 libs)
  string(REPLACE "," ";" libs ${libs})
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/${dir}/test_*.c)
  foreach(src ${srcs})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE ${libs} kxtest_fs PkgConfig::CJSON)
    add_test(NAME unit/${dir}/${name} COMMAND ${name})
    # a cmocka skip() must show as skipped, not passed (testutil.h kx_test_skip)
    set_tests_properties(unit/${dir}/${name} PROPERTIES ENVIRONMENT "${KX_TEST_ENV}"
                         TIMEOUT 300 SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
  endforeach()
endforeach()
# every test_*.c below unit/ is in one of the folders above
file(GLOB_RECURSE KX_UNIT_ALL CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_*.c)
foreach(src ${KX_UNIT_ALL})
  get_filename_component(name ${src} NAME_WE)
  if(NOT TARGET ${name})
    message(FATAL_ERROR "${src}: not in a folder of KX_UNIT_LAYERS (tests/CMakeLists.txt)")
  endif()
endforeach()

# integration/: Python (Debian's python3 with numpy) against a live daemon
find_program(KX_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT KX_PYTHON3)
  find_program(KX_PYTHON3 python3 REQUIRED)
endif()
file(GLOB KX_INTEGRATION_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/test_*.py)
foreach(src ${KX_INTEGRATION_TESTS})
  get_filename_component(name ${src} NAME_WE)
  add_test(NAME integration/${name} COMMAND ${KX_PYTHON3} ${src})
  # kxtest.SKIP_EXIT: a file in which a test skipped (and none failed)
  set_tests_properties(integration/${name} PROPERTIES ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 900
                       SKIP_RETURN_CODE 77)
endforeach()

# interop/: G1 qpos CSVs replayed in MuJoCo (Debian's libmujoco-dev). MuJoCo is required:
# without it the test is registered as a failure, never skipped.
find_library(KX_MUJOCO_LIBRARY mujoco)
find_path(KX_MUJOCO_INCLUDE_DIR mujoco/mujoco.h)
if(KX_MUJOCO_LIBRARY AND KX_MUJOCO_INCLUDE_DIR)
  add_executable(mujoco_replay interop/mujoco_replay.c interop/mujoco_replay_model.c)
  target_include_directories(mujoco_replay PRIVATE ${KX_MUJOCO_INCLUDE_DIR})
  target_link_libraries(mujoco_replay PRIVATE kxcore ${KX_MUJOCO_LIBRARY} m)
  add_test(NAME interop/mujoco_replay
           COMMAND mujoco_replay --model ${CMAKE_SOURCE_DIR}/tests/data/g1/g1_mujoco22.xml
                   --examples ${CMAKE_SOURCE_DIR}/tests/data/examples)
  # the tracker NPZ's bodies and velocities against mj_forward and mj_objectVelocity
  add_executable(mujoco_tracker interop/mujoco_tracker.c interop/mujoco_replay_model.c)
  target_include_directories(mujoco_tracker PRIVATE ${KX_MUJOCO_INCLUDE_DIR})
  target_link_libraries(mujoco_tracker PRIVATE kxcore ${KX_MUJOCO_LIBRARY} m)
  add_test(NAME interop/mujoco_tracker
           COMMAND mujoco_tracker --model ${CMAKE_SOURCE_DIR}/tests/data/g1/g1_mujoco22.xml
                   --examples ${CMAKE_SOURCE_DIR}/tests/data/examples)
  # every hinge column over 10 degrees, negated, must fail the replay
  add_test(NAME interop/mujoco_mutations
           COMMAND mujoco_replay --model ${CMAKE_SOURCE_DIR}/tests/data/g1/g1_mujoco22.xml
                   --examples ${CMAKE_SOURCE_DIR}/tests/data/examples --mutations)
else()
  message(WARNING "libmujoco-dev not found: interop/mujoco_replay will fail")
  add_test(NAME interop/mujoco_replay COMMAND ${CMAKE_COMMAND} -E false)
  add_test(NAME interop/mujoco_mutations COMMAND ${CMAKE_COMMAND} -E false)
  add_test(NAME interop/mujoco_tracker COMMAND ${CMAKE_COMMAND} -E false)
endif()
set_tests_properties(interop/mujoco_replay interop/mujoco_mutations interop/mujoco_tracker PROPERTIES
                     ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 300)

# interop/: every example and the SMPL-X clip exported to FBX in process and read back by
# Assimp (Debian's libassimp-dev); without the library the test fails, never skips.
find_library(KX_ASSIMP_LIBRARY assimp)
find_path(KX_ASSIMP_INCLUDE_DIR assimp/cimport.h)
file(GLOB KX_EXAMPLE_MOTIONS ${CMAKE_SOURCE_DIR}/tests/data/examples/*/motion.npz)
if(KX_ASSIMP_LIBRARY AND KX_ASSIMP_INCLUDE_DIR)
  add_executable(fbx_assimp interop/fbx_assimp.c)
  target_include_directories(fbx_assimp PRIVATE ${KX_ASSIMP_INCLUDE_DIR})
  target_link_libraries(fbx_assimp PRIVATE kxcore ${KX_ASSIMP_LIBRARY} m)
  add_test(NAME interop/fbx_assimp
           COMMAND fbx_assimp ${KX_EXAMPLE_MOTIONS}
                   ${CMAKE_SOURCE_DIR}/tests/data/amass/smplx_synth_amass.npz)
else()
  message(WARNING "libassimp-dev not found: interop/fbx_assimp will fail")
  add_test(NAME interop/fbx_assimp COMMAND ${CMAKE_COMMAND} -E false)
endif()
set_tests_properties(interop/fbx_assimp PROPERTIES ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 300)


# soak/: the daemon under a mixed load (kill -9, SIGHUP, a disk filling) for 60 s here;
# 10 minutes by hand (tests/soak/README.md)
add_test(NAME soak/soak COMMAND ${KX_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/soak/soak.py --seconds 60)
set_tests_properties(soak/soak PROPERTIES ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 600)

# build/check_format: every hand-written C file follows .clang-format
add_test(NAME build/check_format
         COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/check_format.sh ${CMAKE_SOURCE_DIR})

# build/check_layers: includes stay within their layer's roots, the engine names headers by
# path, guards and header names are unique, no source files call each other in a circle
# (from this build's objects), every header compiles alone and with all the others
add_test(NAME build/check_layers
         COMMAND ${KX_PYTHON3} ${CMAKE_SOURCE_DIR}/scripts/check_layers.py --build ${CMAKE_BINARY_DIR}
                 --cc ${CMAKE_C_COMPILER} ${CMAKE_SOURCE_DIR})

# build/check_builds: the production targets built by gcc and clang in every build type,
# as a user would (no KX_WERROR) and with it, failing on any warning; once, in the plain
# build (4 min of CPU; 4 to 15 min on the shared 2 cores)
if(NOT KX_SANITIZE AND NOT KX_FUZZ)
  add_test(NAME build/check_builds
           COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/check_builds.sh ${CMAKE_SOURCE_DIR})
  set_tests_properties(build/check_builds PROPERTIES TIMEOUT 3600 PROCESSORS 2)
endif()

# bench/: the benchmark (built, never run by ctest); fuzz/: libFuzzer targets with
# -DKX_FUZZ=ON, else replay programs that run the committed fuzz inputs once under ctest
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/CMakeLists.txt)
  add_subdirectory(fuzz)
endif()

# client/python: the Python client's pytest suite against live daemons, with Debian's
# python3 (numpy, pytest); python/venv installs the package with pip into a venv (offline,
# --no-build-isolation) and runs the suite against the installed copy.
add_test(NAME python/pytest
         COMMAND ${KX_PYTHON3} -m pytest -q -rs -p no:cacheprovider
                 ${CMAKE_SOURCE_DIR}/client/python/tests
         WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
add_test(NAME python/venv
         COMMAND bash ${CMAKE_SOURCE_DIR}/client/python/tests/run_venv_test.sh ${KX_PYTHON3}
         WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
# conftest.py: exit 77 when a test skipped and none failed
set_tests_properties(python/pytest python/venv PROPERTIES
                     ENVIRONMENT "${KX_TEST_ENV};PYTHONDONTWRITEBYTECODE=1" TIMEOUT 600
                     SKIP_RETURN_CODE 77)
