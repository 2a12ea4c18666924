# The benchmark: built with the tests, never run by ctest. tests/bench/run.py drives it.
add_executable(kx_bench kx_bench.c bench_clips.c bench_export.c bench_e2e.c bench_util.c)
# both ends: bench_clips.c builds each clip's request with the client (kxclient) and turns it
# into motions through the daemon's parser (kxservice), as a pushed clip would be
target_link_libraries(kx_bench PRIVATE kxservice kxclient Threads::Threads)
