# Build step: kimodo-exportd.8 from the daemon's own --man output (the settings table), so
# the man page cannot drift from --help. cmake -DEXE=... -DOUT=... -P man.cmake
execute_process(COMMAND "${EXE}" --man OUTPUT_FILE "${OUT}.tmp" RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  file(REMOVE "${OUT}.tmp")
  message(FATAL_ERROR "${EXE} --man failed: ${rc}")
endif()
file(RENAME "${OUT}.tmp" "${OUT}")
