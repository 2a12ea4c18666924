# Fuzz targets, one source each (fuzz_<name>.c defining LLVMFuzzerTestOneInput).
# - Always: <target>_replay links the target with replay_main.c, and ctest's
#   fuzz/replay_<target> runs it once over the committed seed corpus and regression inputs
#   (so every build, plain or ASan, replays them).
# - With -DKX_FUZZ=ON (clang): the libFuzzer binary <target> as well; scripts/fuzz.sh runs it.
# Each links what it calls, no more: the request parser's targets kxservice, the NPZ
# reader's the engine alone.
set(KX_FUZZ_TARGETS fuzz_frame fuzz_motion fuzz_npz_read)
set(fuzz_frame_LIBS kxservice)    # frames, then the request parser and tokens
set(fuzz_motion_LIBS kxservice)   # a parsed request exported through the job
set(fuzz_npz_read_LIBS kxcore)    # import/npz_read.c
foreach(t ${KX_FUZZ_TARGETS})
  if(KX_FUZZ)
    add_executable(${t} ${t}.c)
    target_link_libraries(${t} PRIVATE ${${t}_LIBS})
    target_link_options(${t} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${t}_replay ${t}.c replay_main.c)
    target_link_libraries(${t}_replay PRIVATE ${${t}_LIBS})
    add_test(NAME fuzz/replay_${t}
             COMMAND ${t}_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t}
                     ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
    set_tests_properties(fuzz/replay_${t} PROPERTIES ENVIRONMENT "${KX_TEST_ENV}" TIMEOUT 300)
  endif()
endforeach()
