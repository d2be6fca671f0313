/* Layout of a moment-pyramid record (VSGL_MATH.md §3.1, §3.5), shared by rsm_mip.cl and
   vsgl_generate.cl. One block of three float4 per lobe kind the scene calls for
   (vsgl_cl.effects): (P, M) (D, w) (mu, 0) = RGB flux sum P, central second moment
   M = sum w |y - mu|^2 (+ the footprints' w A_p/6), weighted direction sum D = sum w r xi, weight
   sum w and the weighted mean position mu. A texel's w = s (P.r + P.g + P.b), with one power of two
   s for the pyramid that brings the total weight near 1 (vsgl_cl/pyramid.py weight_scale): only
   ratios of w, M and D enter a VSGL, and normal weights keep a dim light's means exact (raw flux
   weights of a 1e-36 W/sr light are subnormal) and a bright, large scene's M far from FLT_MAX.
   The diffuse block comes first; a kind compiled out (HAVE_*_LOBES 0) has no block and reads as zero.

   Blocks merge with Chan's parallel formula (merge4), not as raw sums: sum w |y|^2 - w |mu|^2
   loses log10(|mu|^2 / sigma^2) digits (§3.5, §7 #9), 6% of a level-0 variance at N = 1024 near
   the light, where A_p/6 is a few ulps of |y - o|^2. */
#ifndef VSGL_MOMENTS_H
#define VSGL_MOMENTS_H
#include "common.h"

#if !HAVE_DIFFUSE_LOBES && !HAVE_SPECULAR_LOBES
#error "a moment pyramid needs at least one lobe kind"
#endif

#define LOBE_DIFFUSE 0
#define LOBE_SPECULAR 1
#define MOMENT_BLOCK 3
#define DIFFUSE_BASE 0
#define SPECULAR_BASE (MOMENT_BLOCK * HAVE_DIFFUSE_LOBES)
#define MOMENT_STRIDE (MOMENT_BLOCK * (HAVE_DIFFUSE_LOBES + HAVE_SPECULAR_LOBES))

/* Is lobe kind `lobe` in the record?  Its first float4 within the record. */
INLINE int lobe_present(int lobe) { return lobe == LOBE_DIFFUSE ? HAVE_DIFFUSE_LOBES : HAVE_SPECULAR_LOBES; }
INLINE int lobe_base(int lobe) { return lobe == LOBE_DIFFUSE ? DIFFUSE_BASE : SPECULAR_BASE; }

/* The lobe's weight w in a record in global memory (0 if compiled out). */
INLINE float record_weight(__global const float4 *rec, int lobe) {
    return lobe_present(lobe) ? rec[lobe_base(lobe) + 1].w : 0.0f;
}

/* A whole record in registers, its lobe kinds' blocks side by side in `lvec` lanes (float8 with
   both kinds: diffuse in .lo, specular in .hi), so one vector operation merges both kinds. */
#if HAVE_DIFFUSE_LOBES && HAVE_SPECULAR_LOBES
typedef float8 lvec;
/* float8s are put together by halves: Oclgrind's uninitialised-value check crashed (SIGSEGV) on
   the (float8)(float4, float4) constructor */
INLINE float8 lv_pair(float4 lo, float4 hi) {
    float8 v;
    v.lo = lo;
    v.hi = hi;
    return v;
}
#define LV_LOAD(p, k) lv_pair((p)[k], (p)[(k) + MOMENT_BLOCK])
#define LV_STORE(p, k, v) ((p)[k] = (v).lo, (p)[(k) + MOMENT_BLOCK] = (v).hi)
#define LV_SPLAT_W(v) lv_pair((float4)((v).s3), (float4)((v).s7))   /* each kind's w in its lanes */
#define LV_TRACE_TO_W(m, e) ((m).s3 += ((e).s0 + (e).s1) + (e).s2, (m).s7 += ((e).s4 + (e).s5) + (e).s6)
#define LV_BLOCK(v, lobe) ((lobe) == LOBE_DIFFUSE ? (v).lo : (v).hi)
#define LV_FIRST(b) lv_pair((b), (float4)(0.0f))   /* a block as the first lanes */
#define LV_LO(v) ((v).lo)                         /* the first lanes' block */
#else
typedef float4 lvec;
#define LV_LOAD(p, k) ((p)[k])
#define LV_STORE(p, k, v) ((p)[k] = (v))
#define LV_SPLAT_W(v) ((float4)((v).s3))
#define LV_TRACE_TO_W(m, e) ((m).s3 += ((e).s0 + (e).s1) + (e).s2)
#define LV_BLOCK(v, lobe) (lobe_present(lobe) ? (v) : (float4)(0.0f))
#define LV_FIRST(b) (b)
#define LV_LO(v) (v)
#endif

/* A record: (P, M) (D, w) (mu, 0) of each lobe kind, in lanes. */
typedef struct { lvec pm, d, mu; } mrec;

INLINE mrec load_rec(__global const float4 *p) {
    mrec r;
    r.pm = LV_LOAD(p, 0);
    r.d = LV_LOAD(p, 1);
    r.mu = LV_LOAD(p, 2);
    return r;
}

INLINE mrec store_rec(__global float4 *p, mrec r) {
    LV_STORE(p, 0, r.pm);
    LV_STORE(p, 1, r.d);
    LV_STORE(p, 2, r.mu);
    return r;
}

INLINE mrec zero_rec(void) {
    mrec r;
    r.pm = r.d = r.mu = (lvec)(0.0f);
    return r;
}

/* The record of s times the weight: flux, M, D and w scale, the mean stays. */
INLINE mrec scale_rec(mrec r, float s) {
    r.pm *= s;
    r.d *= s;
    return r;
}

/* W_BOOST(T, w): the factor, of type T, that weights and what is divided by them get before a
   division by w. fast_math builds divide by a reciprocal estimate, +inf for a subnormal weight
   (NaN means, measured before the weight scale existed), so there weights below W_SMALL
   (subnormal even after the weight scale: a block with under 1e-20 of the scene's flux) are
   scaled by W_SCALE, a power of two. Elsewhere IEEE division needs no scaling (doing it anyway
   cost mip_reduce 10-25%, measured): the factor is 1, which the compiler folds away. */
#define W_SMALL 0x1p-60f
#define W_SCALE 0x1p64f
#ifdef __FAST_RELAXED_MATH__
#define W_BOOST(T, w) ((w) < W_SMALL ? (T)(W_SCALE) : (T)(1.0f))
#else
#define W_BOOST(T, w) ((T)(1.0f))
#endif

/* Chan's parallel merge of four records, in the order a, b, c, d (§3.5): flux, M, D and w add, the
   mean is the weighted mean, and M gains sum w_i |mu_i - mu|^2. With no weight the mean is a's,
   finite. Divided by W, not multiplied by 1/W, which overflows for W below 2^-128. */
INLINE mrec merge4(mrec a, mrec b, mrec c, mrec d) {
    lvec wa = LV_SPLAT_W(a.d), wb = LV_SPLAT_W(b.d), wc = LV_SPLAT_W(c.d), wd = LV_SPLAT_W(d.d);
    lvec W = ((wa + wb) + wc) + wd, k = W_BOOST(lvec, W);
    lvec y = (((k * wa) * a.mu + (k * wb) * b.mu) + (k * wc) * c.mu) + (k * wd) * d.mu;
    mrec r;
    r.pm = ((a.pm + b.pm) + c.pm) + d.pm;
    r.d = ((a.d + b.d) + c.d) + d.d;
    /* ternaries, not select(): the pip PoCL's built-in select is a library call (PLATFORM_NOTES.md) */
    r.mu = W > 0.0f ? y / (W > 0.0f ? k * W : (lvec)(1.0f)) : a.mu;
    lvec ea = a.mu - r.mu, eb = b.mu - r.mu, ec = c.mu - r.mu, ed = d.mu - r.mu;
    lvec e2 = (wa * (ea * ea) + wb * (eb * eb)) + (wc * (ec * ec) + wd * (ed * ed));
    LV_TRACE_TO_W(r.pm, e2);
    return r;
}

#endif
