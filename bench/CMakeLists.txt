add_executable(bench_render bench_render.cc)
target_link_libraries(bench_render PRIVATE avm_sim benchmark::benchmark)
target_compile_definitions(bench_render PRIVATE AVM_SOURCE_DIR="${AVM_SOURCE_DIR}")
