/* A hash of the bits ec_random and ec_rail produce (normals of 50 seeds, position-mode
 * excitations, long-window coefficients): tests/test_native_rail.py runs it built for this
 * machine and, cross-compiled, under qemu-aarch64 / wine, and wants the same hash. */
#include <stdio.h>
#include <string.h>
#include <stdint.h>
#include "ec_random.h"
#include "ec_rail.h"
static uint64_t bits(double x) { uint64_t u; memcpy(&u, &x, 8); return u; }
int main(void) {
    uint64_t h = 1469598103934665603ULL; /* FNV-1a over the bits of every value */
    char msg[EC_RAIL_MESSAGE];
    for (int s = 0; s < 50; s++) {
        uint64_t e[3] = {(uint64_t)s * 2654435761u, (uint64_t)(s % 6), (uint64_t)(s * 7 + 2147483648LL)};
        ec_pcg64 rng; ec_pcg64_from_entropy(&rng, e, 3);
        for (int k = 0; k < 20000; k++) { uint64_t u = bits(ec_standard_normal(&rng)); for (int b = 0; b < 8; b++) { h ^= (u >> (8*b)) & 0xff; h *= 1099511628211ULL; } }
    }
    ec_filtered_noise n;
    if (ec_filtered_noise_init(&n, 0.6e-3, 3, 21, 3, 6, 4096, 4, msg)) return 1;
    double out[12];
    for (int k = 0; k < 30000; k++) {
        ec_rail_position_excitation(&n, 5e-3, 4.2, 2.2, k * 1.3e-3, out, msg);
        for (int j = 0; j < 12; j++) { uint64_t u = bits(out[j]); for (int b = 0; b < 8; b++) { h ^= (u >> (8*b)) & 0xff; h *= 1099511628211ULL; } }
    }
    double c[1001]; ec_rail_smoothing_coeffs(1001, 200, c);
    for (int j = 0; j < 1001; j++) { uint64_t u = bits(c[j]); for (int b = 0; b < 8; b++) { h ^= (u >> (8*b)) & 0xff; h *= 1099511628211ULL; } }
    ec_filtered_noise_free(&n);
    printf("%016llx\n", (unsigned long long)h);
    return 0;
}
