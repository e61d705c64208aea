#!/usr/bin/env bash
# Build a C fuzzing harness with libFuzzer, AddressSanitizer and UBSan (needs clang), then run
# it for ${2:-60} seconds: tests/fuzz/run.sh [speck|geometry|triangulate|face_walk|vertices|smooth|dwt] [SECONDS]. Crashing
# inputs land in tests/fuzz/crash-*; the corpus grows in tests/fuzz/corpus-NAME (both ignored
# by git). tests/test_sanitizers.py runs the same harnesses in CI, shorter.
set -euo pipefail
cd "$(dirname "$0")"
name="${1:-speck}"
case "$name" in
speck) cores=(speck.c speck_encode.c speck_decode.c) ;;
*) cores=("$name.c") ;;
esac
clang -g -O1 -std=c11 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
    -I../../codec/c "fuzz_$name.c" "${cores[@]/#/../../codec/c/}" -lm -o "fuzz_$name"
mkdir -p "corpus-$name"
"./fuzz_$name" -max_total_time="${2:-60}" -max_len=4096 -artifact_prefix=./ "corpus-$name"
