/* numpy's SeedSequence -> PCG64 -> standard_normal, bit for bit (see ec_random.h) */
#include "ec_random.h"

#include <math.h>

#include "ec_ziggurat_tables.h"

/* SeedSequence's hash constants (numpy bit_generator design notes) */
#define SS_INIT_A UINT32_C(0x43b0d7e5)
#define SS_MULT_A UINT32_C(0x931e8875)
#define SS_INIT_B UINT32_C(0x8b51f9dd)
#define SS_MULT_B UINT32_C(0x58f38ded)
#define SS_MIX_MULT_L UINT32_C(0xca01f9dd)
#define SS_MIX_MULT_R UINT32_C(0x4973f715)
#define SS_XSHIFT 16

/* PCG's default 128-bit multiplier */
static const ec_u128 PCG_MULT = {UINT64_C(0x2360ED051FC65DA4), UINT64_C(0x4385DF649FCCF645)};

/* ------------------------------------------------------------------ SeedSequence */

size_t ec_int_to_words(uint64_t value, uint32_t *out)
{
    size_t n = 0;
    if (value == 0) {
        out[n++] = 0;
    }
    while (value > 0) {
        out[n++] = (uint32_t)(value & UINT32_C(0xffffffff));
        value >>= 32;
    }
    return n;
}

/* one word of the entropy hashed with the running constant (which advances) */
static uint32_t hashmix(uint32_t value, uint32_t *hash_const)
{
    value ^= *hash_const;
    *hash_const *= SS_MULT_A;
    value *= *hash_const;
    value ^= value >> SS_XSHIFT;
    return value;
}

static uint32_t mix(uint32_t x, uint32_t y)
{
    uint32_t result = SS_MIX_MULT_L * x - SS_MIX_MULT_R * y;
    result ^= result >> SS_XSHIFT;
    return result;
}

void ec_seed_sequence_pool(const uint32_t *words, size_t n, uint32_t pool[EC_SEED_POOL_SIZE])
{
    uint32_t hash_const = SS_INIT_A;
    size_t i, src, dst;
    for (i = 0; i < EC_SEED_POOL_SIZE; i++) {
        pool[i] = hashmix(i < n ? words[i] : 0u, &hash_const);
    }
    /* every word of the pool into every other, so late words reach early ones */
    for (src = 0; src < EC_SEED_POOL_SIZE; src++) {
        for (dst = 0; dst < EC_SEED_POOL_SIZE; dst++) {
            if (src != dst) {
                pool[dst] = mix(pool[dst], hashmix(pool[src], &hash_const));
            }
        }
    }
    /* entropy beyond the pool size, each word into every pool word */
    for (src = EC_SEED_POOL_SIZE; src < n; src++) {
        for (dst = 0; dst < EC_SEED_POOL_SIZE; dst++) {
            pool[dst] = mix(pool[dst], hashmix(words[src], &hash_const));
        }
    }
}

void ec_seed_sequence_generate_state(const uint32_t pool[EC_SEED_POOL_SIZE], uint32_t *out, size_t n_words)
{
    uint32_t hash_const = SS_INIT_B;
    size_t i;
    for (i = 0; i < n_words; i++) {
        uint32_t value = pool[i % EC_SEED_POOL_SIZE];
        value ^= hash_const;
        hash_const *= SS_MULT_B;
        value *= hash_const;
        value ^= value >> SS_XSHIFT;
        out[i] = value;
    }
}

/* ------------------------------------------------------------------ 128-bit arithmetic */

static ec_u128 u128_add(ec_u128 a, ec_u128 b)
{
    ec_u128 r;
    r.lo = a.lo + b.lo;
    r.hi = a.hi + b.hi + (r.lo < a.lo);
    return r;
}

/* the full 128-bit product of two 64-bit numbers, from 32-bit halves */
static ec_u128 u64_mul_full(uint64_t a, uint64_t b)
{
    const uint64_t mask = UINT64_C(0xffffffff);
    uint64_t a_lo = a & mask, a_hi = a >> 32, b_lo = b & mask, b_hi = b >> 32;
    uint64_t lo_lo = a_lo * b_lo, hi_lo = a_hi * b_lo, lo_hi = a_lo * b_hi, hi_hi = a_hi * b_hi;
    uint64_t cross = (lo_lo >> 32) + (hi_lo & mask) + lo_hi; /* < 2**64 + ... : fits, see below */
    ec_u128 r;
    /* cross <= (2**32-1) + (2**32-1) + (2**32-1)**2 < 2**64 */
    r.lo = (cross << 32) | (lo_lo & mask);
    r.hi = hi_hi + (hi_lo >> 32) + (cross >> 32);
    return r;
}

/* a * b mod 2**128 */
static ec_u128 u128_mul(ec_u128 a, ec_u128 b)
{
    ec_u128 r = u64_mul_full(a.lo, b.lo);
    r.hi += a.hi * b.lo + a.lo * b.hi;
    return r;
}

/* ------------------------------------------------------------------ PCG64 */

static void pcg_step(ec_pcg64 *rng)
{
    rng->state = u128_add(u128_mul(rng->state, PCG_MULT), rng->inc);
}

void ec_pcg64_seed(ec_pcg64 *rng, const uint32_t pool[EC_SEED_POOL_SIZE])
{
    uint32_t w[8];
    uint64_t v[4];
    ec_u128 initstate, initseq;
    size_t k;
    ec_seed_sequence_generate_state(pool, w, 8);
    for (k = 0; k < 4; k++) { /* 32-bit words read as little-endian 64-bit ones */
        v[k] = (uint64_t)w[2 * k] | ((uint64_t)w[2 * k + 1] << 32);
    }
    initstate.hi = v[0];
    initstate.lo = v[1];
    initseq.hi = v[2];
    initseq.lo = v[3];
    /* PCG's srandom: inc = (initseq << 1) | 1; step; state += initstate; step */
    rng->inc.hi = (initseq.hi << 1) | (initseq.lo >> 63);
    rng->inc.lo = (initseq.lo << 1) | 1u;
    rng->state.hi = 0;
    rng->state.lo = 0;
    pcg_step(rng);
    rng->state = u128_add(rng->state, initstate);
    pcg_step(rng);
}

void ec_pcg64_from_entropy(ec_pcg64 *rng, const uint64_t *values, size_t n)
{
    /* a few values at most (the rail uses 3): the words fit on the stack */
    uint32_t words[16 * EC_SEED_WORDS_PER_VALUE];
    uint32_t pool[EC_SEED_POOL_SIZE];
    size_t i, m = 0;
    if (n > 16) {
        n = 16;
    }
    for (i = 0; i < n; i++) {
        m += ec_int_to_words(values[i], words + m);
    }
    ec_seed_sequence_pool(words, m, pool);
    ec_pcg64_seed(rng, pool);
}

uint64_t ec_pcg64_next64(ec_pcg64 *rng)
{
    uint64_t x;
    unsigned rot;
    pcg_step(rng);
    /* XSL-RR: xor the halves, rotate right by the top 6 bits */
    x = rng->state.hi ^ rng->state.lo;
    rot = (unsigned)(rng->state.hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

double ec_pcg64_next_double(ec_pcg64 *rng)
{
    return (double)(ec_pcg64_next64(rng) >> 11) * (1.0 / 9007199254740992.0);
}

/* ------------------------------------------------------------------ normals */

double ec_standard_normal(ec_pcg64 *rng)
{
    for (;;) {
        uint64_t r = ec_pcg64_next64(rng);
        int idx = (int)(r & 0xff);
        uint64_t rabs;
        int negative;
        double x;
        r >>= 8;
        negative = (int)(r & 1u);
        rabs = (r >> 1) & UINT64_C(0x000fffffffffffff);
        x = (double)rabs * ec_ziggurat_wi[idx];
        if (negative) {
            x = -x;
        }
        if (rabs < ec_ziggurat_ki[idx]) {
            return x; /* inside the layer's rectangle: ~99.3 % of draws */
        }
        if (idx == 0) {
            /* the tail beyond r (Marsaglia's method); 1 - U keeps log away from 0 */
            for (;;) {
                double xx = -EC_ZIGGURAT_NOR_INV_R * log1p(-ec_pcg64_next_double(rng));
                double yy = -log1p(-ec_pcg64_next_double(rng));
                if (yy + yy > xx * xx) {
                    return ((rabs >> 8) & 1u) ? -(EC_ZIGGURAT_NOR_R + xx) : EC_ZIGGURAT_NOR_R + xx;
                }
            }
        }
        /* the wedge between the rectangle and the density */
        if ((ec_ziggurat_fi[idx - 1] - ec_ziggurat_fi[idx]) * ec_pcg64_next_double(rng) + ec_ziggurat_fi[idx]
            < exp(-0.5 * x * x)) {
            return x;
        }
    }
}

void ec_standard_normal_fill(ec_pcg64 *rng, size_t n, double *out)
{
    size_t i;
    for (i = 0; i < n; i++) {
        out[i] = ec_standard_normal(rng);
    }
}
