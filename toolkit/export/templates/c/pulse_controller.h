/*
 * pulse_controller.h - runtime of the fuzzy-logic pulse controller (Popovic, Gorinevsky and
 * Goldenberg: narrow torque pulses that finish the positioning of a mechanism with stick-slip
 * friction). Shipped verbatim by `toolkit export --target c`; the table it runs is generated in
 * pulse_table.c / pulse_table.h beside it.
 *
 * Semantics (identical, bit for bit, to the toolkit's reference `toolkit.controller.pulse`):
 *   error = desired - measured position [counts].
 *   -deadzone <= error <= deadzone      no pulse: 0 samples written.
 *   error <  d[0]                       the first node's pulse.
 *   error >= d[n_nodes - 1]             the last node's pulse.
 *   d[j] <= error < d[j + 1]            the bracketing nodes blended (Sugeno defuzzification of
 *                                       the triangular memberships, the paper's eq. 13):
 *       w         = (float)(error - d[j]) / (float)(d[j + 1] - d[j])
 *       torque[i] = Q_j[i] + w * (Q_j+1[i] - Q_j[i])     subtract, multiply, add: 3 roundings
 *   the shorter node pulse padded with zeros; the pulse has max(len Q_j, len Q_j+1) samples.
 *
 * Floating point: IEEE-754 binary32 `float`, round to nearest, no fused multiply-add and no
 * extended precision. pulse_controller.c turns contraction off itself (`#pragma STDC
 * FP_CONTRACT OFF` for compilers that honour it, `#pragma GCC optimize ("fp-contract=off")` for
 * GCC in GNU modes); with GCC, `-std=c99` also implies -ffp-contract=off. On x87 targets
 * (FLT_EVAL_METHOD 2) compile with -std=c99 (excess precision "standard"): each result is then
 * rounded to float on assignment, and binary32 operations computed in wider precision and rounded
 * once are exact. Compilers that contract despite the pragma (clang's -ffp-contract=fast) cannot
 * fuse the blend either: its product is stored to a volatile before the add.
 * Do not compile with -ffast-math (or -Ofast): it allows reassociation, contraction and
 * flush-to-zero of subnormals, so the pulses would differ from the reference and from the test
 * vectors without any other sign. GCC and clang then define __FAST_MATH__, and this header stops
 * the build with #error; only the float path refuses it, since the DAC path (PC_NO_FLOAT) has no
 * floating point. Linking with -ffast-math is not detected here, yet GCC then links start-up code
 * that turns on flush-to-zero for the whole program: the test program catches that where the
 * table's pulses have subnormal values.
 *
 * Properties: C99, no heap, no libm, no mutable globals (reentrant: every function may run
 * concurrently from interrupts or threads), integer bracket search (binary search on int32),
 * tables are const. Define PC_NO_FLOAT to compile the integer DAC path alone (no floating point
 * type or operation anywhere, for firmware without an FPU).
 */
#ifndef PULSE_CONTROLLER_H
#define PULSE_CONTROLLER_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PULSE_CONTROLLER_VERSION 1

/* Return codes of pc_pulse and pc_pulse_dac (a count of samples when >= 0). */
#define PC_ERR_NULL (-1)     /* table or output buffer is NULL */
#define PC_ERR_CAPACITY (-2) /* capacity negative or smaller than the pulse; nothing written */
#define PC_ERR_TABLE (-3)    /* malformed table (no nodes, NULL arrays) */

#ifndef PC_NO_FLOAT
#ifdef __FAST_MATH__
#error "pulse_controller.h: do not compile with -ffast-math (or -Ofast): it reorders and contracts the float arithmetic, so pulses would differ from the toolkit's reference and its test vectors"
#endif

/*
 * A controller table with torque samples in N*m. Node k's samples are
 * torque[offset[k]] .. torque[offset[k + 1] - 1]; displacement[] strictly increases.
 */
typedef struct pc_table {
    int32_t n_nodes;            /* number of interpolation nodes, >= 1 */
    int32_t deadzone;           /* no pulse for |error| <= deadzone [counts] */
    int32_t capacity;           /* longest pulse the table can emit [samples] */
    float sample_period;        /* control sample period of the torque samples [s] */
    float pulse_period;         /* time between pulses, T in the paper [s] */
    const int32_t *displacement; /* node displacements, n_nodes [counts] */
    const int32_t *offset;      /* start of each node's samples in torque, n_nodes + 1 */
    const float *torque;        /* every node's torque samples, concatenated [N*m] */
} pc_table;

/*
 * Write the pulse for an error into torque[0 .. capacity - 1].
 * Returns the number of samples written (0 inside the deadzone), or PC_ERR_NULL,
 * PC_ERR_CAPACITY or PC_ERR_TABLE (negative) with nothing written.
 * A buffer of pc_capacity(table) samples (the generated <NAME>_CAPACITY) always suffices.
 */
int32_t pc_pulse(const pc_table *table, int32_t error_counts, float *torque, int32_t capacity);

/* Control sample period: one torque sample per period [s]; 0 for a NULL table. */
float pc_sample_period(const pc_table *table);

/* Time between pulses: apply at most one pulse per pulse period [s]; 0 for a NULL table. */
float pc_pulse_period(const pc_table *table);

/* Longest pulse of the table [samples]; PC_ERR_NULL for a NULL table. */
int32_t pc_capacity(const pc_table *table);
#endif /* PC_NO_FLOAT */

/*
 * The same controller in signed DAC codes, for firmware without an FPU (integer arithmetic only).
 * A code c commands the torque c * full_scale / code_max [N*m], code_max = 2^(dac_bits - 1) - 1;
 * zero torque is code 0 (add 2^(dac_bits - 1) for an offset-binary DAC). Node codes were rounded
 * from the float table at export time (half away from zero). Same deadzone, ends and bracket as
 * pc_pulse; in the bracket d[j] <= error < d[j + 1], with num = error - d[j] and
 * den = d[j + 1] - d[j] (0 <= num < den < 2^24), in 64-bit integers:
 *     code[i] = C_j[i] + round(num * (C_j+1[i] - C_j[i]) / den)     rounding half away from zero
 * the shorter node padded with code 0.
 */
typedef struct pc_dac_table {
    int32_t n_nodes;            /* number of interpolation nodes, >= 1 */
    int32_t deadzone;           /* no pulse for |error| <= deadzone [counts] */
    int32_t capacity;           /* longest pulse the table can emit [samples] */
    int32_t dac_bits;           /* DAC width, 2 .. 24 [bits] */
    int32_t code_max;           /* 2^(dac_bits - 1) - 1: the code of +full scale */
    uint32_t sample_period_ns;  /* control sample period [ns] */
    uint32_t pulse_period_ns;   /* time between pulses [ns] */
    const int32_t *displacement; /* node displacements, n_nodes [counts] */
    const int32_t *offset;      /* start of each node's codes in code, n_nodes + 1 */
    const int32_t *code;        /* every node's DAC codes, concatenated */
} pc_dac_table;

/*
 * Write the pulse for an error as DAC codes into codes[0 .. capacity - 1].
 * Returns the number of samples written (0 inside the deadzone), or a negative PC_ERR_* code
 * with nothing written.
 */
int32_t pc_pulse_dac(const pc_dac_table *table, int32_t error_counts, int32_t *codes,
                     int32_t capacity);

/* Control sample period [ns]; 0 for a NULL table. */
uint32_t pc_dac_sample_period_ns(const pc_dac_table *table);

/* Time between pulses [ns]; 0 for a NULL table. */
uint32_t pc_dac_pulse_period_ns(const pc_dac_table *table);

/* Longest pulse of the table [samples]; PC_ERR_NULL for a NULL table. */
int32_t pc_dac_capacity(const pc_dac_table *table);

#ifdef __cplusplus
}
#endif

#endif /* PULSE_CONTROLLER_H */
