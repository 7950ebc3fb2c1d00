/*
 * pulse_controller.c - runtime of the fuzzy-logic pulse controller; see pulse_controller.h for
 * the semantics. Shipped verbatim by `toolkit export --target c`.
 *
 * C99, no heap, no libm, no mutable state: reentrant. The float path and the integer DAC path
 * share the bracket search; PC_NO_FLOAT compiles the DAC path alone.
 */
#include "pulse_controller.h"

/*
 * Fused multiply-add would change the roundings of the blend: turn contraction off. The pragma is
 * not enough everywhere (clang's -ffp-contract=fast ignores it), so the blend's product also
 * passes through a volatile, which no compiler may fuse into the add that follows.
 */
#if defined(__GNUC__) && !defined(__clang__)
#if !defined(__STRICT_ANSI__)
#pragma GCC optimize("fp-contract=off")
#endif
#else
#pragma STDC FP_CONTRACT OFF
#endif

/*
 * Index j of the bracket d[j] <= e < d[j + 1], for d[0] <= e < d[n - 1] (n >= 2): binary search
 * on integers, O(log n).
 */
static int32_t pc_bracket(const int32_t *d, int32_t n, int32_t e)
{
    int32_t lo = 0;
    int32_t hi = n - 1;
    while (hi - lo > 1) {
        const int32_t mid = lo + (hi - lo) / 2;
        if (d[mid] <= e) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}

/* Which node(s) an error selects: 0 none (deadzone), 1 node `j` alone, 2 the bracket j, j + 1. */
static int32_t pc_select(const int32_t *d, int32_t n, int32_t deadzone, int32_t e, int32_t *j)
{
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
    *j = pc_bracket(d, n, e);
    return 2;
}

#ifndef PC_NO_FLOAT

int32_t pc_pulse(const pc_table *table, int32_t error_counts, float *torque, int32_t capacity)
{
    int32_t j = 0;
    int32_t i;
    int32_t kind;
    if (table == 0 || torque == 0) {
        return PC_ERR_NULL;
    }
    if (table->n_nodes < 1 || table->displacement == 0 || table->offset == 0 ||
        table->torque == 0 || table->deadzone < 0) {
        return PC_ERR_TABLE;
    }
    if (capacity < 0) {
        return PC_ERR_CAPACITY;
    }
    kind = pc_select(table->displacement, table->n_nodes, table->deadzone, error_counts, &j);
    if (kind == 0) {
        return 0;
    }
    if (kind == 1) {
        const float *q = table->torque + table->offset[j];
        const int32_t len = table->offset[j + 1] - table->offset[j];
        if (len > capacity) {
            return PC_ERR_CAPACITY;
        }
        for (i = 0; i < len; ++i) {
            torque[i] = q[i];
        }
        return len;
    } else {
        const int32_t *d = table->displacement;
        const float *ql = table->torque + table->offset[j];
        const float *qr = table->torque + table->offset[j + 1];
        const int32_t len_l = table->offset[j + 1] - table->offset[j];
        const int32_t len_r = table->offset[j + 2] - table->offset[j + 1];
        const int32_t len = len_l > len_r ? len_l : len_r;
        /* Both differences are exact integers below 2^24, hence exact in float. */
        const float num = (float)(error_counts - d[j]);
        const float den = (float)(d[j + 1] - d[j]);
        const float w = num / den;
        if (len > capacity) {
            return PC_ERR_CAPACITY;
        }
        for (i = 0; i < len; ++i) {
            const float left = i < len_l ? ql[i] : 0.0f;
            const float right = i < len_r ? qr[i] : 0.0f;
            const float diff = right - left;
            volatile float prod = w * diff; /* rounded here, whatever the contraction mode */
            torque[i] = left + prod;
        }
        return len;
    }
}

float pc_sample_period(const pc_table *table)
{
    return table == 0 ? 0.0f : table->sample_period;
}

float pc_pulse_period(const pc_table *table)
{
    return table == 0 ? 0.0f : table->pulse_period;
}

int32_t pc_capacity(const pc_table *table)
{
    return table == 0 ? PC_ERR_NULL : table->capacity;
}

#endif /* PC_NO_FLOAT */

/* round(a / b) for b > 0, halves away from zero, in integers. */
static int64_t pc_div_round(int64_t a, int64_t b)
{
    if (a >= 0) {
        return (2 * a + b) / (2 * b);
    }
    return -((-2 * a + b) / (2 * b));
}

int32_t pc_pulse_dac(const pc_dac_table *table, int32_t error_counts, int32_t *codes,
                     int32_t capacity)
{
    int32_t j = 0;
    int32_t i;
    int32_t kind;
    if (table == 0 || codes == 0) {
        return PC_ERR_NULL;
    }
    if (table->n_nodes < 1 || table->displacement == 0 || table->offset == 0 ||
        table->code == 0 || table->deadzone < 0) {
        return PC_ERR_TABLE;
    }
    if (capacity < 0) {
        return PC_ERR_CAPACITY;
    }
    kind = pc_select(table->displacement, table->n_nodes, table->deadzone, error_counts, &j);
    if (kind == 0) {
        return 0;
    }
    if (kind == 1) {
        const int32_t *c = table->code + table->offset[j];
        const int32_t len = table->offset[j + 1] - table->offset[j];
        if (len > capacity) {
            return PC_ERR_CAPACITY;
        }
        for (i = 0; i < len; ++i) {
            codes[i] = c[i];
        }
        return len;
    } else {
        const int32_t *d = table->displacement;
        const int32_t *cl = table->code + table->offset[j];
        const int32_t *cr = table->code + table->offset[j + 1];
        const int32_t len_l = table->offset[j + 1] - table->offset[j];
        const int32_t len_r = table->offset[j + 2] - table->offset[j + 1];
        const int32_t len = len_l > len_r ? len_l : len_r;
        const int64_t num = (int64_t)error_counts - (int64_t)d[j];
        const int64_t den = (int64_t)d[j + 1] - (int64_t)d[j];
        if (len > capacity) {
            return PC_ERR_CAPACITY;
        }
        for (i = 0; i < len; ++i) {
            const int64_t left = i < len_l ? cl[i] : 0;
            const int64_t right = i < len_r ? cr[i] : 0;
            codes[i] = (int32_t)(left + pc_div_round(num * (right - left), den));
        }
        return len;
    }
}

uint32_t pc_dac_sample_period_ns(const pc_dac_table *table)
{
    return table == 0 ? 0u : table->sample_period_ns;
}

uint32_t pc_dac_pulse_period_ns(const pc_dac_table *table)
{
    return table == 0 ? 0u : table->pulse_period_ns;
}

int32_t pc_dac_capacity(const pc_dac_table *table)
{
    return table == 0 ? PC_ERR_NULL : table->capacity;
}
