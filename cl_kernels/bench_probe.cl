/* Probe kernels of `vsgl-cl bench kernels` (vsgl_cl/kernel_bench.py): the device's practical
   arithmetic ceiling, its copy bandwidth, and the cost of each built-in the hot loops call.
   Plain OpenCL C 1.2. Built with -DVW=1|2|4|8|16 (common.h: `real` = floatVW, the type the hot
   loops compute in) and, for fma_probe, -DNCH=8|16 independent chains and -DFMA_FORM
   0 = plain x * a + b (contracted to a hardware FMA), 1 = fma(), 2 = mad().

   Every chain starts from a distinct per-lane value read from `init`, so the compiler cannot
   turn a splat vector into one scalar lane, and every result is stored, so nothing is dead. */
#include "common.h"

#ifndef NCH
#define NCH 16
#endif
#ifndef FMA_FORM
#define FMA_FORM 0
#endif

/* VW consecutive floats of `init` at chain j, plus a per-work-item offset. */
#define INIT(j) (VLOAD(j, init) + (real)(off))

/* Sum of the chains' lanes, stored per work-item so nothing is dead code. */
#if VW == 1
#define LANE_SUM(v) (v)
#elif VW == 2
#define LANE_SUM(v) ((v).s0 + (v).s1)
#elif VW == 4
#define LANE_SUM(v) (((v).s0 + (v).s1) + ((v).s2 + (v).s3))
#elif VW == 8
#define LANE_SUM(v) ((((v).s0 + (v).s1) + ((v).s2 + (v).s3)) + (((v).s4 + (v).s5) + ((v).s6 + (v).s7)))
#else
#define LANE_SUM(v) (((((v).s0 + (v).s1) + ((v).s2 + (v).s3)) + (((v).s4 + (v).s5) + ((v).s6 + (v).s7))) + \
                     ((((v).s8 + (v).s9) + ((v).sa + (v).sb)) + (((v).sc + (v).sd) + ((v).se + (v).sf))))
#endif

/* ------------------------------------------------------------------------------------------ */
/* FMA-bound probe: NCH independent chains x <- x a + b, `iters` steps each; 2 flops per step
   and lane. a, b are kernel arguments (nothing folds); |a| < 1 keeps x finite and normal. */
#if FMA_FORM == 1
#define FSTEP(x) x = fma(x, av, bv)
#elif FMA_FORM == 2
#define FSTEP(x) x = mad(x, av, bv)
#else
#define FSTEP(x) x = x * av + bv
#endif

__kernel void fma_probe(int iters, float a, float b, __global const float *init, __global float *out) {
    int i = get_global_id(0);
    float off = (float)i * 1e-7f;
    real av = (real)(a), bv = (real)(b);
    real x0 = INIT(0), x1 = INIT(1), x2 = INIT(2), x3 = INIT(3), x4 = INIT(4), x5 = INIT(5), x6 = INIT(6), x7 = INIT(7);
#if NCH > 8
    real x8 = INIT(8), x9 = INIT(9), x10 = INIT(10), x11 = INIT(11), x12 = INIT(12), x13 = INIT(13), x14 = INIT(14),
         x15 = INIT(15);
#endif
    for (int k = 0; k < iters; ++k) {
        FSTEP(x0); FSTEP(x1); FSTEP(x2); FSTEP(x3); FSTEP(x4); FSTEP(x5); FSTEP(x6); FSTEP(x7);
#if NCH > 8
        FSTEP(x8); FSTEP(x9); FSTEP(x10); FSTEP(x11); FSTEP(x12); FSTEP(x13); FSTEP(x14); FSTEP(x15);
#endif
    }
    real s = ((x0 + x1) + (x2 + x3)) + ((x4 + x5) + (x6 + x7));
#if NCH > 8
    s += ((x8 + x9) + (x10 + x11)) + ((x12 + x13) + (x14 + x15));
#endif
    out[i] = LANE_SUM(s);
}

/* ------------------------------------------------------------------------------------------ */
/* Device copy bandwidth: one real (VW floats) read and written per work-item. */
__kernel void copy_probe(__global const real *src, __global real *dst) {
    int i = get_global_id(0);
    dst[i] = src[i];
}

/* ------------------------------------------------------------------------------------------ */
/* Built-in microbenchmarks: 8 independent chains x <- OP(x), `iters` steps, VW lanes. Each OP
   is one FMA-shaped pre-step p = x a + b (which keeps x in the built-in's domain) and one call;
   bi_base is the pre-step alone, so (time(OP) - time(base)) is the cost of the call.
   Domains (a, b, c from the host, kernel_bench.BUILTINS): each map sends its range into itself. */
#define PRE(x) ((x) * av + bv)
#define OP_base(x) PRE(x)
#define OP_fma(x) fma(x, av, bv)
#define OP_mad(x) mad(x, av, bv)
#define OP_mul(x) (PRE(x) * cv)
#define OP_add(x) (PRE(x) + cv)
#define OP_div(x) (cv / PRE(x))
#define OP_recip(x) (1.0f / PRE(x))
#define OP_exp(x) exp(PRE(x))
#define OP_exp2(x) exp2(PRE(x))
#define OP_expm1(x) expm1(PRE(x))
#define OP_log(x) log(PRE(x))
#define OP_log2(x) log2(PRE(x))
#define OP_erf(x) erf(PRE(x))
#define OP_erfc(x) erfc(PRE(x))
#define OP_sqrt(x) sqrt(PRE(x))
#define OP_rsqrt(x) rsqrt(PRE(x))
#define OP_sin(x) sin(PRE(x))
#define OP_cos(x) cos(PRE(x))
#define OP_acos(x) acos(PRE(x))
#define OP_atan2(x) atan2(PRE(x), cv)
#define OP_fmax(x) fmax(PRE(x), cv)
#define OP_fmin(x) fmin(PRE(x), cv)
#define OP_clamp(x) clamp(PRE(x), -cv, cv)
#define OP_select(x) select(PRE(x), cv, PRE(x) > cv)
#define OP_copysign(x) copysign(PRE(x), cv)
#define OP_fabs(x) fabs(PRE(x))
#define OP_native_exp(x) native_exp(PRE(x))
#define OP_native_log(x) native_log(PRE(x))
#define OP_native_sqrt(x) native_sqrt(PRE(x))
#define OP_native_rsqrt(x) native_rsqrt(PRE(x))
#define OP_native_recip(x) native_recip(PRE(x))
#define OP_native_divide(x) native_divide(cv, PRE(x))
#define OP_native_sin(x) native_sin(PRE(x))

/* ------------------------------------------------------------------------------------------ */
/* The plain-arithmetic forms of pmath.h (included by common.h), beside the built-ins. */

#define OP_plain_max(x) plain_max(PRE(x), cv)
#define OP_plain_min(x) plain_min(PRE(x), cv)
#define OP_plain_clamp(x) plain_clamp(PRE(x), -cv, cv)
#define OP_plain_select(x) plain_select(PRE(x), cv, PRE(x) > cv)
#define OP_plain_exp(x) plain_exp(PRE(x))
#define OP_plain_expm1(x) plain_expm1(PRE(x))
#define OP_plain_erf(x) plain_erf(PRE(x))
#define OP_plain_erfc(x) plain_erfc(PRE(x))
#define OP_plain_sqrt(x) plain_sqrt(PRE(x))
#define OP_plain_rsqrt(x) plain_rsqrt(PRE(x))
#define OP_plain_fabs(x) plain_fabs(PRE(x))

#define BUILTIN_BENCH(name)                                                                         \
    __kernel void bi_##name(int iters, float a, float b, float c, __global const float *init,       \
                            __global float *out) {                                                  \
        int i = get_global_id(0);                                                                   \
        float off = (float)i * 1e-7f;                                                               \
        real av = (real)(a), bv = (real)(b), cv = (real)(c);                                        \
        real x0 = INIT(0), x1 = INIT(1), x2 = INIT(2), x3 = INIT(3), x4 = INIT(4), x5 = INIT(5),    \
             x6 = INIT(6), x7 = INIT(7);                                                            \
        for (int k = 0; k < iters; ++k) {                                                           \
            x0 = OP_##name(x0); x1 = OP_##name(x1); x2 = OP_##name(x2); x3 = OP_##name(x3);         \
            x4 = OP_##name(x4); x5 = OP_##name(x5); x6 = OP_##name(x6); x7 = OP_##name(x7);         \
        }                                                                                           \
        real s = ((x0 + x1) + (x2 + x3)) + ((x4 + x5) + (x6 + x7));                                 \
        out[i] = LANE_SUM(s);                                                                       \
    }

BUILTIN_BENCH(base)
BUILTIN_BENCH(fma)
BUILTIN_BENCH(mad)
BUILTIN_BENCH(mul)
BUILTIN_BENCH(add)
BUILTIN_BENCH(div)
BUILTIN_BENCH(recip)
BUILTIN_BENCH(exp)
BUILTIN_BENCH(exp2)
BUILTIN_BENCH(expm1)
BUILTIN_BENCH(log)
BUILTIN_BENCH(log2)
BUILTIN_BENCH(erf)
BUILTIN_BENCH(erfc)
BUILTIN_BENCH(sqrt)
BUILTIN_BENCH(rsqrt)
BUILTIN_BENCH(sin)
BUILTIN_BENCH(cos)
BUILTIN_BENCH(acos)
BUILTIN_BENCH(atan2)
BUILTIN_BENCH(fmax)
BUILTIN_BENCH(fmin)
BUILTIN_BENCH(clamp)
BUILTIN_BENCH(select)
BUILTIN_BENCH(copysign)
BUILTIN_BENCH(fabs)
BUILTIN_BENCH(native_exp)
BUILTIN_BENCH(native_log)
BUILTIN_BENCH(native_sqrt)
BUILTIN_BENCH(native_rsqrt)
BUILTIN_BENCH(native_recip)
BUILTIN_BENCH(native_divide)
BUILTIN_BENCH(native_sin)
BUILTIN_BENCH(plain_max)
BUILTIN_BENCH(plain_min)
BUILTIN_BENCH(plain_clamp)
BUILTIN_BENCH(plain_select)
BUILTIN_BENCH(plain_exp)
BUILTIN_BENCH(plain_expm1)
BUILTIN_BENCH(plain_erf)
BUILTIN_BENCH(plain_erfc)
BUILTIN_BENCH(plain_sqrt)
BUILTIN_BENCH(plain_rsqrt)
BUILTIN_BENCH(plain_fabs)

/* ------------------------------------------------------------------------------------------ */
/* Elementwise evaluation for the accuracy check of the plain forms against the built-ins and
   float64 (kernel_bench.ACCURACY_OPS gives the codes). */
__kernel void eval_fn(int n, int op, __global const float *x, __global float *y) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real v = VLOAD(i, x), r;
    switch (op) {
        case 0: r = exp(v); break;
        case 1: r = plain_exp(v); break;
        case 2: r = expm1(v); break;
        case 3: r = plain_expm1(v); break;
        case 4: r = erf(v); break;
        case 5: r = plain_erf(v); break;
        case 6: r = erfc(v); break;
        default: r = plain_erfc(v); break;
    }
    VSTORE(r, i, y);
}

/* vmf_sharpness_to_axis_length of sg.h, for its cost (rsm_mip.cl's rsm_moments calls it once per
   texel, at VW = 1). */
#include "sg.h"
__kernel void vmf_axis_length(int n, __global const float *x, __global float *y) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    VSTORE(vmf_sharpness_to_axis_length(VLOAD(i, x)), i, y);
}
