/*
 * fuzz_pulse.c - libFuzzer harness of the C runtime (pc_pulse, pc_pulse_dac), built with
 * AddressSanitizer and UndefinedBehaviorSanitizer by fuzz/build_pulse.py against tables that
 * `toolkit export --target c` wrote (symbols toy, awkward, wide and their _DAC twins).
 *
 * Input: records of 10 bytes, as many as the input holds:
 *     byte 0      table: index into TABLES (modulo their number)
 *     byte 1      mode: bit 0 the DAC table (pc_pulse_dac) instead of pc_pulse; (mode >> 1) % 9
 *                 the argument variant: 0 as given, 1 NULL table, 2 NULL buffer, 3..8 a copy of
 *                 the table made malformed (n_nodes 0, n_nodes negative, displacement NULL,
 *                 offset NULL, samples NULL, deadzone negative)
 *     bytes 2-5   error [counts], int32 little-endian
 *     bytes 6-9   capacity [samples], int32 little-endian (negative, zero, small or huge)
 *
 * The buffer is allocated with exactly the capacity passed (at most MOST samples: no pulse of
 * these tables is longer, so a write past MOST is as much a bug as one past the capacity) and
 * filled with a canary, so ASan reports any write past it. Properties, checked on every call:
 *   - the return is PC_ERR_NULL for a NULL table or buffer, PC_ERR_TABLE for a malformed table,
 *     PC_ERR_CAPACITY for a negative capacity or one below the pulse, else the pulse's length,
 *     0 .. capacity (0 inside the deadzone), computed here independently (linear bracket search);
 *   - a negative return wrote nothing, a count n wrote nothing past n samples;
 *   - the samples are the reference's (eq. 13 in float32, or the integer DAC blend), bit for bit;
 *   - the float and DAC tables have the same nodes, offsets, deadzone and capacity, and the
 *     capacity is the longest node pulse.
 * A broken property aborts (libFuzzer saves the input as a crash-* file).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pulse_controller.h"

#pragma STDC FP_CONTRACT OFF

extern const pc_table toy;
extern const pc_table awkward;
extern const pc_table wide;
extern const pc_dac_table toy_DAC;
extern const pc_dac_table awkward_DAC;
extern const pc_dac_table wide_DAC;

static const pc_table *const TABLES[] = {&toy, &awkward, &wide};
static const pc_dac_table *const DAC_TABLES[] = {&toy_DAC, &awkward_DAC, &wide_DAC};
#define N_TABLES ((int)(sizeof(TABLES) / sizeof(TABLES[0])))
#define RECORD 10
#define MOST 256
#define CANARY 0xA5u

static void fail(const char *what, int table, int dac, int variant, int32_t error, int32_t cap,
                 int32_t got, int32_t want)
{
    fprintf(stderr,
            "fuzz_pulse: %s: table %d %s variant %d error %ld capacity %ld: returned %ld, "
            "expected %ld\n",
            what, table, dac ? "pc_pulse_dac" : "pc_pulse", variant, (long)error, (long)cap,
            (long)got, (long)want);
    abort();
}

/* Which nodes an error selects, by a linear search: 0 none, 1 node *j, 2 the bracket *j, *j+1. */
static int select_nodes(const int32_t *d, int32_t n, int32_t deadzone, int32_t e, int32_t *j)
{
    int32_t k;
    if (e >= -deadzone && e <= deadzone) {
        return 0;
    }
    if (e < d[0]) {
        *j = 0;
        return 1;
    }
    if (e >= d[n - 1]) {
        *j = n - 1;
        return 1;
    }
    for (k = 0; k + 1 < n; ++k) {
        if (d[k] <= e && e < d[k + 1]) {
            *j = k;
            return 2;
        }
    }
    abort(); /* unreachable: d increases strictly */
}

static int32_t node_len(const int32_t *offset, int32_t k)
{
    return offset[k + 1] - offset[k];
}

/* The pulse's length and, into want[], its samples: the reference semantics. */
static int32_t expected_float(const pc_table *t, int32_t e, uint32_t *want)
{
    int32_t j = 0;
    int32_t i;
    const int kind = select_nodes(t->displacement, t->n_nodes, t->deadzone, e, &j);
    if (kind == 0) {
        return 0;
    }
    if (kind == 1) {
        const int32_t len = node_len(t->offset, j);
        for (i = 0; i < len; ++i) {
            memcpy(&want[i], &t->torque[t->offset[j] + i], sizeof(float));
        }
        return len;
    }
    {
        const int32_t len_l = node_len(t->offset, j);
        const int32_t len_r = node_len(t->offset, j + 1);
        const int32_t len = len_l > len_r ? len_l : len_r;
        const float num = (float)(e - t->displacement[j]);
        const float den = (float)(t->displacement[j + 1] - t->displacement[j]);
        const float w = num / den;
        for (i = 0; i < len; ++i) {
            const float left = i < len_l ? t->torque[t->offset[j] + i] : 0.0f;
            const float right = i < len_r ? t->torque[t->offset[j + 1] + i] : 0.0f;
            const float diff = right - left;
            const float prod = w * diff;
            const float sample = left + prod;
            memcpy(&want[i], &sample, sizeof(float));
        }
        return len;
    }
}

/* round(a / b), b > 0, halves away from zero, from the quotient and remainder. */
static int64_t div_round(int64_t a, int64_t b)
{
    const int64_t q = a / b;
    const int64_t r = a % b; /* same sign as a */
    const int64_t twice = r < 0 ? -2 * r : 2 * r;
    if (twice >= b) {
        return a < 0 ? q - 1 : q + 1;
    }
    return q;
}

static int32_t expected_dac(const pc_dac_table *t, int32_t e, uint32_t *want)
{
    int32_t j = 0;
    int32_t i;
    const int kind = select_nodes(t->displacement, t->n_nodes, t->deadzone, e, &j);
    if (kind == 0) {
        return 0;
    }
    if (kind == 1) {
        const int32_t len = node_len(t->offset, j);
        for (i = 0; i < len; ++i) {
            want[i] = (uint32_t)t->code[t->offset[j] + i];
        }
        return len;
    }
    {
        const int32_t len_l = node_len(t->offset, j);
        const int32_t len_r = node_len(t->offset, j + 1);
        const int32_t len = len_l > len_r ? len_l : len_r;
        const int64_t num = (int64_t)e - t->displacement[j];
        const int64_t den = (int64_t)t->displacement[j + 1] - t->displacement[j];
        for (i = 0; i < len; ++i) {
            const int64_t left = i < len_l ? t->code[t->offset[j] + i] : 0;
            const int64_t right = i < len_r ? t->code[t->offset[j + 1] + i] : 0;
            want[i] = (uint32_t)(int32_t)(left + div_round(num * (right - left), den));
        }
        return len;
    }
}

static void check_tables(void)
{
    int k;
    int32_t n;
    for (k = 0; k < N_TABLES; ++k) {
        const pc_table *f = TABLES[k];
        const pc_dac_table *d = DAC_TABLES[k];
        int32_t longest = 0;
        if (f->n_nodes != d->n_nodes || f->deadzone != d->deadzone ||
            f->capacity != d->capacity || f->capacity > MOST) {
            fail("float and DAC tables differ", k, 1, 0, 0, 0, d->n_nodes, f->n_nodes);
        }
        for (n = 0; n < f->n_nodes; ++n) {
            if (f->displacement[n] != d->displacement[n] || f->offset[n + 1] != d->offset[n + 1]) {
                fail("float and DAC nodes differ", k, 1, 0, f->displacement[n], n, 0, 0);
            }
            if (n > 0 && f->displacement[n] <= f->displacement[n - 1]) {
                fail("displacements do not increase", k, 0, 0, f->displacement[n], n, 0, 0);
            }
            longest = node_len(f->offset, n) > longest ? node_len(f->offset, n) : longest;
        }
        if (longest != f->capacity || pc_capacity(f) != f->capacity ||
            pc_dac_capacity(d) != d->capacity) {
            fail("capacity is not the longest node pulse", k, 0, 0, 0, 0, f->capacity, longest);
        }
    }
    if (pc_capacity(0) != PC_ERR_NULL || pc_dac_capacity(0) != PC_ERR_NULL) {
        fail("capacity of a NULL table", 0, 0, 0, 0, 0, pc_capacity(0), PC_ERR_NULL);
    }
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    check_tables();
    return 0;
}

/* One call: the variant's arguments, the return and the buffer checked. */
static void one_call(int k, int dac, int variant, int32_t error, int32_t capacity)
{
    const int32_t alloc = capacity < 0 ? 0 : (capacity > MOST ? MOST : capacity);
    const size_t bytes = (size_t)alloc * 4u;
    unsigned char *buffer = (unsigned char *)malloc(bytes ? bytes : 1u);
    uint32_t want[MOST];
    pc_table f = *TABLES[k];
    pc_dac_table d = *DAC_TABLES[k];
    int32_t expect;
    int32_t got;
    size_t i;
    size_t from;
    if (buffer == 0) {
        abort();
    }
    memset(buffer, CANARY, bytes ? bytes : 1u);
    switch (variant) {
    case 3: f.n_nodes = 0; d.n_nodes = 0; break;
    case 4: f.n_nodes = (error & 1) ? -1 : INT32_MIN; d.n_nodes = f.n_nodes; break;
    case 5: f.displacement = 0; d.displacement = 0; break;
    case 6: f.offset = 0; d.offset = 0; break;
    case 7: f.torque = 0; d.code = 0; break;
    case 8: f.deadzone = (error & 1) ? -1 : INT32_MIN; d.deadzone = f.deadzone; break;
    default: break;
    }
    if (variant == 1 || variant == 2) {
        expect = PC_ERR_NULL;
    } else if (variant >= 3) {
        expect = PC_ERR_TABLE;
    } else if (capacity < 0) {
        expect = PC_ERR_CAPACITY;
    } else {
        expect = dac ? expected_dac(&d, error, want) : expected_float(&f, error, want);
        if (expect > capacity) {
            expect = PC_ERR_CAPACITY;
        }
    }
    if (dac) {
        got = pc_pulse_dac(variant == 1 ? 0 : &d, error, variant == 2 ? 0 : (int32_t *)buffer,
                           capacity);
    } else {
        got = pc_pulse(variant == 1 ? 0 : &f, error, variant == 2 ? 0 : (float *)buffer,
                       capacity);
    }
    if (got != expect) {
        fail("wrong return", k, dac, variant, error, capacity, got, expect);
    }
    if (got > 0 && memcmp(buffer, want, (size_t)got * 4u) != 0) {
        fail("samples differ from the reference", k, dac, variant, error, capacity, got, expect);
    }
    from = got > 0 ? (size_t)got * 4u : 0u;
    for (i = from; i < bytes; ++i) {
        if (buffer[i] != CANARY) {
            fail("wrote past the samples it returned", k, dac, variant, error, capacity, got,
                 (int32_t)(i / 4u));
        }
    }
    free(buffer);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    while (size >= RECORD) {
        int32_t error;
        int32_t capacity;
        const int k = data[0] % N_TABLES;
        const int dac = data[1] & 1;
        const int variant = (data[1] >> 1) % 9;
        uint32_t raw;
        raw = (uint32_t)data[2] | (uint32_t)data[3] << 8 | (uint32_t)data[4] << 16 |
              (uint32_t)data[5] << 24;
        memcpy(&error, &raw, 4);
        raw = (uint32_t)data[6] | (uint32_t)data[7] << 8 | (uint32_t)data[8] << 16 |
              (uint32_t)data[9] << 24;
        memcpy(&capacity, &raw, 4);
        one_call(k, dac, variant, error, capacity);
        data += RECORD;
        size -= RECORD;
    }
    return 0;
}
