/* A main() for the libFuzzer harnesses where libFuzzer is absent (GCC): replays each file
 * named on the command line, then `-random=K` inputs from a fixed xorshift sequence, through
 * LLVMFuzzerTestOneInput. Built with ASan + UBSan, it finds what the corpus and those inputs
 * reach, without the fuzzer's search.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int main(int argc, char **argv) {
    long random = 0, files = 0;
    for (int i = 1; i < argc; i++) {
        if (strncmp(argv[i], "-random=", 8) == 0) {
            random = strtol(argv[i] + 8, NULL, 10);
            continue;
        }
        FILE *f = fopen(argv[i], "rb");
        if (!f) {
            perror(argv[i]);
            return 2;
        }
        static uint8_t buf[1 << 20];
        size_t n = fread(buf, 1, sizeof buf, f);
        fclose(f);
        LLVMFuzzerTestOneInput(buf, n);
        files++;
    }
    uint64_t x = 0x9E3779B97F4A7C15ull;
    static uint8_t buf[4096];
    for (long r = 0; r < random; r++) {
        size_t n = 4 + (size_t)(r % 1024);
        for (size_t i = 0; i < n; i++) {
            x ^= x << 13, x ^= x >> 7, x ^= x << 17;
            buf[i] = (uint8_t)(x >> 24);
        }
        LLVMFuzzerTestOneInput(buf, n);
    }
    printf("replayed %ld files and %ld random inputs\n", files, random);
    return 0;
}
