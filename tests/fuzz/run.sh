#!/usr/bin/env bash
# Build the SPECK fuzzer with libFuzzer, AddressSanitizer and UBSan (needs clang), then run
# it for ${1:-60} seconds. Crashing inputs land in tests/fuzz/crash-*; the corpus grows in
# tests/fuzz/corpus (both ignored by git).
set -euo pipefail
cd "$(dirname "$0")"
clang -g -O1 -std=c11 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
    -I../../codec/c fuzz_speck.c ../../codec/c/speck.c -lm -o fuzz_speck
mkdir -p corpus
./fuzz_speck -max_total_time="${1:-60}" -max_len=4096 -artifact_prefix=./ corpus
