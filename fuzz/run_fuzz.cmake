# Builds the libFuzzer target with clang++ (-fsanitize=fuzzer,address,undefined) and runs it
# briefly. Used by the markers_fuzz test when the project compiler is not Clang.
execute_process(COMMAND ${CLANGXX} -std=c++20 -O1 -g -fsanitize=fuzzer,address,undefined
                        -fno-sanitize-recover=all -I${SOURCE_DIR}/include -I${EIGEN_DIR}
                        ${SOURCE_DIR}/fuzz/fuzz_markers.cpp -o ${WORK_DIR}/fuzz_markers
                RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "building the fuzzer failed (${rc})")
endif()
execute_process(COMMAND ${WORK_DIR}/fuzz_markers -runs=${RUNS} -max_len=4096 -seed=1
                WORKING_DIRECTORY ${WORK_DIR} RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the fuzzer found a failure (${rc})")
endif()
