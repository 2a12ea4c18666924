# Build step: a man page from the program's own --man output (the daemon's settings table,
# the CLI's --help texts), so the man page cannot drift from --help. cmake -DEXE=... -DOUT=... -P man.cmake
execute_process(COMMAND "${EXE}" --man OUTPUT_FILE "${OUT}.tmp" RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  file(REMOVE "${OUT}.tmp")
  message(FATAL_ERROR "${EXE} --man failed: ${rc}")
endif()
file(RENAME "${OUT}.tmp" "${OUT}")
