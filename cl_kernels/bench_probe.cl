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
/* Candidate replacements in plain arithmetic (the pip PoCL 3.0-rc2 runs several built-ins far
   below the FMA rate; PLATFORM_NOTES.md). kernel_bench measures their cost beside the built-ins,
   their accuracy against float64, and sg_shading.cl rebuilt with them (the block between the
   markers is prepended to that source; nothing of the pipeline is edited).
   BEGIN CANDIDATES */
#ifndef VSGL_BENCH_CANDIDATES
#define VSGL_BENCH_CANDIDATES
#define CAND __attribute__((overloadable)) inline

/* max / min / select by a comparison and the ternary operator (one compare + one blend). NaN:
   cand_max(NaN, y) = y as fmax, but cand_max(x, NaN) = NaN (fmax gives x). */
#define CAND_SCALAR_AND_VECTOR(T, M)                                                               \
    CAND T cand_max(T a, T b) { return a > b ? a : b; }                                           \
    CAND T cand_min(T a, T b) { return a < b ? a : b; }                                           \
    CAND T cand_clamp(T x, T lo, T hi) { return cand_min(cand_max(x, lo), hi); }                  \
    CAND T cand_select(T a, T b, M c) { return c ? b : a; }
CAND_SCALAR_AND_VECTOR(float, int)
#if VW > 1
CAND_SCALAR_AND_VECTOR(real, rmask)
CAND real cand_max(real a, float b) { return cand_max(a, (real)(b)); }
CAND real cand_min(real a, float b) { return cand_min(a, (real)(b)); }
CAND real cand_clamp(real x, float lo, float hi) { return cand_clamp(x, (real)(lo), (real)(hi)); }
#endif

#if VW == 1
#define AS_INTS(x) as_int(x)
#define AS_REALS(x) as_float(x)
#else
#define AS_INTS(x) CAT(as_int, VW)(x)
#define AS_REALS(x) CAT(as_float, VW)(x)
#endif

/* exp: Cody-Waite reduction x = n ln2 + r (n by the 1.5 * 2^23 rounding trick, no rint()), the
   Cephes expf polynomial on |r| <= ln2/2 (~1 ulp), 2^n as two exponent-bit factors (n up to
   128). Results below FLT_MIN flush to 0 (no denormals); above 88.72 give +inf. */
#define CAND_EXP(T, I, ASI, ASR)                                                                   \
    CAND T cand_exp(T x) {                                                                        \
        T xc = cand_min(cand_max(x, -87.33654f), 88.72283f);                                      \
        T t = xc * 1.44269504088896341f + 12582912.0f;                                            \
        T n = t - 12582912.0f;                                                                    \
        T r = xc - n * 0.693359375f;                                                              \
        r = r - n * -2.12194440e-4f;                                                              \
        T p = 1.9875691500e-4f;                                                                   \
        p = p * r + 1.3981999507e-3f;                                                             \
        p = p * r + 8.3334519073e-3f;                                                             \
        p = p * r + 4.1665795894e-2f;                                                             \
        p = p * r + 1.6666665459e-1f;                                                             \
        p = p * r + 5.0000001201e-1f;                                                             \
        p = p * (r * r) + r + 1.0f;                                                               \
        I ni = ASI(t) - 0x4B400000;                                                               \
        I h = ni >> 1;                                                                            \
        T y = p * ASR((h + 127) << 23) * ASR((ni - h + 127) << 23);                               \
        y = cand_select(y, (T)(0.0f), x < -87.33654f);                                            \
        return cand_select(y, (T)(INFINITY), x > 88.72283f);                                      \
    }
CAND_EXP(float, int, as_int, as_float)
#if VW > 1
CAND_EXP(real, rmask, AS_INTS, AS_REALS)
#endif

/* expm1: Taylor series to x^9 on |x| < ln 2 (truncation < 1.1e-8 relative), exp(x) - 1 outside
   (no cancellation there: |exp(x) - 1| >= 1/2). */
#define CAND_EXPM1(T)                                                                              \
    CAND T cand_expm1(T x) {                                                                      \
        T p = x * (1.0f / 362880.0f) + (1.0f / 40320.0f);                                         \
        p = p * x + (1.0f / 5040.0f);                                                             \
        p = p * x + (1.0f / 720.0f);                                                              \
        p = p * x + (1.0f / 120.0f);                                                              \
        p = p * x + (1.0f / 24.0f);                                                               \
        p = p * x + (1.0f / 6.0f);                                                                \
        p = p * x + 0.5f;                                                                         \
        p = p * (x * x) + x;                                                                      \
        return cand_select(cand_exp(x) - 1.0f, p, x > -0.693147f && x < 0.693147f);               \
    }
CAND_EXPM1(float)
#if VW > 1
CAND_EXPM1(real)
#endif

/* erfc: Numerical Recipes' erfcc (Chebyshev fit, fractional error < 1.2e-7 for all x) with
   t = 1/(1 + |x|/2); erfc(-x) = 2 - erfc(x). erf: the odd Taylor series to x^15 on |x| < 1/2
   (relative accuracy where erf -> 0), 1 - erfc(|x|) with the sign of x outside. */
#define CAND_ERF(T)                                                                                \
    CAND T cand_erfc(T x) {                                                                       \
        T z = cand_select(x, -x, x < 0.0f);                                                       \
        T t = 1.0f / (0.5f * z + 1.0f);                                                           \
        T p = t * 0.17087277f - 0.82215223f;                                                      \
        p = p * t + 1.48851587f;                                                                  \
        p = p * t - 1.13520398f;                                                                  \
        p = p * t + 0.27886807f;                                                                  \
        p = p * t - 0.18628806f;                                                                  \
        p = p * t + 0.09678418f;                                                                  \
        p = p * t + 0.37409196f;                                                                  \
        p = p * t + 1.00002368f;                                                                  \
        p = p * t - 1.26551223f;                                                                  \
        T r = t * cand_exp(p - z * z);                                                            \
        return cand_select(r, 2.0f - r, x < 0.0f);                                                \
    }                                                                                             \
    CAND T cand_erf(T x) {                                                                        \
        T s = x * x;                                                                              \
        T p = s * -1.3227513e-5f + 1.0683761e-4f;                                                 \
        p = p * s - 7.5757576e-4f;                                                                \
        p = p * s + 4.6296296e-3f;                                                                \
        p = p * s - 2.3809524e-2f;                                                                \
        p = p * s + 0.1f;                                                                         \
        p = p * s - 0.33333333f;                                                                  \
        p = p * s + 1.0f;                                                                         \
        p = p * (x * 1.1283791671f);                                                              \
        T z = cand_select(x, -x, x < 0.0f);                                                       \
        T q = 1.0f - cand_erfc(z);                                                                \
        q = cand_select(q, -q, x < 0.0f);                                                         \
        return cand_select(q, p, z < 0.5f);                                                       \
    }
CAND_ERF(float)
#if VW > 1
CAND_ERF(real)
#endif

/* vmf_sharpness_to_axis_length (sg.h, §1.7) without atan2 and sin: for lam <= 8 the root of
   x^3 - lam x^2 - 3x + lam in [0, 1] from the rational guess lam (lam + 1)/(lam^2 + 2 lam + 3)
   (relative error < 8.1e-2, exact slopes at 0 and infinity) and two Newton steps (quadratic:
   8e-2 -> 5e-5 -> 1e-10); above 8 the 1 - e form of sg.h unchanged (2 = SG_BANERJEE_SPLIT 8,
   33554432 = SG_BANERJEE_CUTOFF). */
#define CAND_VMF(T)                                                                                \
    CAND T cand_vmf_axis_length(T lam) {                                                          \
        T r = lam * (lam + 1.0f) / ((lam + 2.0f) * lam + 3.0f);                                   \
        for (int k = 0; k < 2; ++k) {                                                             \
            T g = r * (r * r - 3.0f) + lam * ((1.0f - r) * (1.0f + r));                           \
            T dg = 3.0f * r * r - 2.0f * lam * r - 3.0f;                                          \
            r = cand_clamp(r - g / cand_select(dg, (T)(-1.0f), dg == 0.0f), 0.0f, 1.0f);          \
        }                                                                                         \
        T il = 1.0f / cand_max(lam, 1.0f);                                                        \
        T e = il - 0.5f * il * il;                                                                \
        for (int k = 0; k < 2; ++k) {                                                             \
            T h = lam * e * (2.0f - e) - (2.0f + e * e * (e - 3.0f));                             \
            T dh = lam * (2.0f - 2.0f * e) + e * (6.0f - 3.0f * e);                               \
            e -= h / dh;                                                                          \
        }                                                                                         \
        r = cand_select(r, cand_clamp(1.0f - e, 0.0f, 1.0f), lam > 8.0f);                         \
        return cand_select(r, (T)(1.0f), lam > 33554432.0f);                                      \
    }
CAND_VMF(float)
#if VW > 1
CAND_VMF(real)
#endif

#endif
/* END CANDIDATES */

#define OP_cand_max(x) cand_max(PRE(x), cv)
#define OP_cand_min(x) cand_min(PRE(x), cv)
#define OP_cand_clamp(x) cand_clamp(PRE(x), -cv, cv)
#define OP_cand_select(x) cand_select(PRE(x), cv, PRE(x) > cv)
#define OP_cand_exp(x) cand_exp(PRE(x))
#define OP_cand_expm1(x) cand_expm1(PRE(x))
#define OP_cand_erf(x) cand_erf(PRE(x))
#define OP_cand_erfc(x) cand_erfc(PRE(x))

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
BUILTIN_BENCH(cand_max)
BUILTIN_BENCH(cand_min)
BUILTIN_BENCH(cand_clamp)
BUILTIN_BENCH(cand_select)
BUILTIN_BENCH(cand_exp)
BUILTIN_BENCH(cand_expm1)
BUILTIN_BENCH(cand_erf)
BUILTIN_BENCH(cand_erfc)

/* ------------------------------------------------------------------------------------------ */
/* Elementwise evaluation for the accuracy check of the candidates against the built-ins and
   float64 (kernel_bench.ACCURACY_OPS gives the codes). */
__kernel void eval_fn(int n, int op, __global const float *x, __global float *y) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real v = VLOAD(i, x), r;
    switch (op) {
        case 0: r = exp(v); break;
        case 1: r = cand_exp(v); break;
        case 2: r = expm1(v); break;
        case 3: r = cand_expm1(v); break;
        case 4: r = erf(v); break;
        case 5: r = cand_erf(v); break;
        case 6: r = erfc(v); break;
        default: r = cand_erfc(v); break;
    }
    VSTORE(r, i, y);
}

/* vmf_sharpness_to_axis_length as sg.h has it (which = 0) and its trig-free candidate (1), for
   their cost and agreement (rsm_mip.cl's rsm_moments calls it once per texel, at VW = 1). */
#include "sg.h"
__kernel void vmf_axis_length(int n, int which, __global const float *x, __global float *y) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real v = VLOAD(i, x);
    VSTORE(which ? cand_vmf_axis_length(v) : vmf_sharpness_to_axis_length(v), i, y);
}
