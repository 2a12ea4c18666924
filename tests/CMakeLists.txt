pkg_check_modules(CMOCKA REQUIRED IMPORTED_TARGET cmocka)

set(KX_TEST_ENV
  "KX_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data"
  "KX_BIN=${CMAKE_BINARY_DIR}/bin"
  "KX_SOURCE=${CMAKE_SOURCE_DIR}"
  "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1"
  "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")

# unit/: one cmocka program per module, test_<module>.c
file(GLOB KX_UNIT_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_*.c)
foreach(src ${KX_UNIT_TESTS})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE kxservice kxclient PkgConfig::CMOCKA)
  add_test(NAME unit/${name} COMMAND ${name})
  # a cmocka skip() must show as skipped, not passed (testutil.h kx_test_skip)
  set_tests_properties(unit/${name} PROPERTIES ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 300
                       SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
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
  add_executable(mujoco_replay interop/mujoco_replay.c)
  target_include_directories(mujoco_replay PRIVATE ${KX_MUJOCO_INCLUDE_DIR})
  target_link_libraries(mujoco_replay PRIVATE kxservice kxclient ${KX_MUJOCO_LIBRARY} m)
  add_test(NAME interop/mujoco_replay
           COMMAND mujoco_replay --model ${CMAKE_SOURCE_DIR}/tests/data/g1/g1_mujoco22.xml
                   --examples ${CMAKE_SOURCE_DIR}/tests/data/examples)
  # every hinge column over 10 degrees, negated, must fail the replay
  add_test(NAME interop/mujoco_mutations
           COMMAND mujoco_replay --model ${CMAKE_SOURCE_DIR}/tests/data/g1/g1_mujoco22.xml
                   --examples ${CMAKE_SOURCE_DIR}/tests/data/examples --mutations)
else()
  message(WARNING "libmujoco-dev not found: interop/mujoco_replay will fail")
  add_test(NAME interop/mujoco_replay COMMAND ${CMAKE_COMMAND} -E false)
  add_test(NAME interop/mujoco_mutations COMMAND ${CMAKE_COMMAND} -E false)
endif()
set_tests_properties(interop/mujoco_replay interop/mujoco_mutations PROPERTIES
                     ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 300)

# interop/: every example and the SMPL-X clip exported to FBX in process and read back by
# Assimp (Debian's libassimp-dev); without the library the test fails, never skips.
find_library(KX_ASSIMP_LIBRARY assimp)
find_path(KX_ASSIMP_INCLUDE_DIR assimp/cimport.h)
file(GLOB KX_EXAMPLE_MOTIONS ${CMAKE_SOURCE_DIR}/tests/data/examples/*/motion.npz)
if(KX_ASSIMP_LIBRARY AND KX_ASSIMP_INCLUDE_DIR)
  add_executable(fbx_assimp interop/fbx_assimp.c)
  target_include_directories(fbx_assimp PRIVATE ${KX_ASSIMP_INCLUDE_DIR})
  target_link_libraries(fbx_assimp PRIVATE kxservice kxclient ${KX_ASSIMP_LIBRARY} m)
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
