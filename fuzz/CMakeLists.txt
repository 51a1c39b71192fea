# libFuzzer targets (clang only): configure with
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DAVM_FUZZ=ON
# and run scripts/fuzz.sh. Everything in the build is compiled with
# AddressSanitizer + UndefinedBehaviorSanitizer and libFuzzer's coverage.
set(AVM_SCENARIO_SOURCES
  ${AVM_SOURCE_DIR}/sim/scenario/scenario.cc
  ${AVM_SOURCE_DIR}/sim/scenario/json_reader.cc
  ${AVM_SOURCE_DIR}/sim/scenario/trajectory.cc)
function(avm_fuzzer name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${AVM_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE avm_core nlohmann_json::nlohmann_json)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(${name} PRIVATE AVM_SHARED_DIR="${AVM_SHARED_DIR}")
endfunction()
avm_fuzzer(fuzz_scenario fuzz_scenario.cc ${AVM_SCENARIO_SOURCES})
avm_fuzzer(fuzz_rig fuzz_rig.cc)
avm_fuzzer(fuzz_image fuzz_image.cc)
target_link_libraries(fuzz_image PRIVATE ${OpenCV_LIBS})
