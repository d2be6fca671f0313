/* The RSM moment pyramid (VSGL_MATH.md §3.1-3.2, §3.5). Built with VW = 1: one texel per
   work-item.

   Input, per texel (vsgl_cl/pyramid.py packs it from the Embree RSM), VPL_STRIDE float4:
     (y, A_p) (n_p, alpha) (w_l, separable) (P_d, 0) (P_s, 0)
   Output, per pyramid texel, MOMENT_STRIDE float4 of *sums* over the texel's block (moments.h):
     (P_d, Q_d) (D_d, 0) (Y_d, 0) | (P_s, Q_s) (D_s, 0) (Y_s, 0)
   with weights w_d = P_d.r + P_d.g + P_d.b (and w_s), positions y - o relative to the face's
   local origin o, Y = w (y - o), Q = w (|y - o|^2 + A_p/6) and D = w r xi (§3.1). A_p/6 is the
   trace of a square footprint's covariance (2 x A_p/12), so a single texel's VSGL has the
   per-axis variance A_p/12 of its own patch instead of 0 (the §3.5 floor). Pyramid layout: face
   f, level l, row y, column x at f * face_stride + level_offset(l) + y * (N >> l) + x. */
#include "common.h"
#include "sg.h"
#include "moments.h"

#define VPL_STRIDE 5

/* Specular VPL lobe (§2.4): axis reflect(-w_i, m) about the dominant visible normal m
   (Dupuy & Benyoub 2023), sharpness (2/alpha^2 - 2) m_z / (4 |w_i.m|), both capped at 2^41. */
inline void specular_lobe(float3 n, float3 wi, float alpha, float3 *axis, float *lam) {
    float a2 = alpha * alpha;
    float wz = dot(n, wi);
    float3 wxy = wi - wz * n;
    float xy2 = pm_max(dot(wxy, wxy), 0.0f);
    float t = sqrt(a2 * xy2 + wz * wz);
    /* t + wz cancels for wz < 0: use alpha^2 |w_xy|^2 / (t - wz) there (§7 #12) */
    float tz = wz >= 0.0f ? t + wz : a2 * xy2 / pm_max(t - wz, FLT_MIN);
    float3 m = a2 * wxy + tz * n;
    float ml = length(m);
    m = ml > FLT_MIN ? m / ml : n;
    float wm = dot(wi, m);
    *axis = 2.0f * wm * m - wi;
    float lh = pm_min(2.0f / a2 - 2.0f, SG_LAMBDA_MAX);
    *lam = pm_min(lh * dot(m, n) / pm_max(4.0f * fabs(wm), FLT_MIN), SG_LAMBDA_MAX);
}

__kernel void rsm_moments(int texels_per_face, int face_stride, __global const float4 *vpl,
                          __global const float4 *origins, __global float4 *pyramid) {
    int t = get_global_id(0), f = get_global_id(1);
    int src = f * texels_per_face + t;
    __global const float4 *v = vpl + VPL_STRIDE * src;
    float3 y = v[0].xyz - origins[f].xyz, n = v[1].xyz, wl = v[2].xyz;
    float area = v[0].w, alpha = pm_max(v[1].w, ALPHA_MIN);
    float3 pd = v[3].xyz, ps = v[4].xyz;
    float wd = pd.x + pd.y + pd.z, ws = ps.x + ps.y + ps.z;
    float q = dot(y, y) + area * (1.0f / 6.0f);
    __global float4 *o = pyramid + MOMENT_STRIDE * (f * face_stride + t);
#if HAVE_DIFFUSE_LOBES
    o[DIFFUSE_BASE] = (float4)(pd, wd * q);
    o[DIFFUSE_BASE + 1] = (float4)(wd * SG_LAMBERT_AXIS_LENGTH * n, 0.0f);
    o[DIFFUSE_BASE + 2] = (float4)(wd * y, 0.0f);
#endif
#if HAVE_SPECULAR_LOBES
    float3 axis;
    float lam;
    specular_lobe(n, wl, alpha, &axis, &lam);
    float rs = vmf_sharpness_to_axis_length(lam);
    o[SPECULAR_BASE] = (float4)(ps, ws * q);
    o[SPECULAR_BASE + 1] = (float4)(ws * rs * axis, 0.0f);
    o[SPECULAR_BASE + 2] = (float4)(ws * y, 0.0f);
#endif
}

/* The reduction (§3.2: sums stay linear, so a level-l texel is the sum of its 2x2 children).
   One launch reduces `depth` (1-4) levels: each work-item sums the 2^depth x 2^depth block of
   level l under its level-(l + depth) texel and writes every level in between from private
   sums, so intermediate levels are never read back and the small top levels cost no launches
   of their own. The float32 sums keep the pairwise tree of one level per launch,
   (a0 + a1) + (b0 + b1) at every level (bit-identical). A helper does one float4, component k,
   of the records: p and the o's point at component k; rp, r1.. are row strides in float4.
   Reads (level l) and writes (levels l+1..) never overlap: restrict. */
#define S MOMENT_STRIDE
#define IN __global const float4 *restrict
#define OUT __global float4 *restrict
inline float4 mip1(IN p, int rp, OUT o1) {
    float4 s = (p[0] + p[S]) + (p[rp] + p[rp + S]);
    *o1 = s;
    return s;
}
inline float4 mip2(IN p, int rp, OUT o1, int r1, OUT o2) {
    float4 s = (mip1(p, rp, o1) + mip1(p + 2 * S, rp, o1 + S)) +
               (mip1(p + 2 * rp, rp, o1 + r1) + mip1(p + 2 * (rp + S), rp, o1 + r1 + S));
    *o2 = s;
    return s;
}
inline float4 mip3(IN p, int rp, OUT o1, int r1, OUT o2, int r2, OUT o3) {
    float4 s = (mip2(p, rp, o1, r1, o2) + mip2(p + 4 * S, rp, o1 + 2 * S, r1, o2 + S)) +
               (mip2(p + 4 * rp, rp, o1 + 2 * r1, r1, o2 + r2) +
                mip2(p + 4 * (rp + S), rp, o1 + 2 * (r1 + S), r1, o2 + r2 + S));
    *o3 = s;
    return s;
}
inline float4 mip4(IN p, int rp, OUT o1, int r1, OUT o2, int r2, OUT o3, int r3, OUT o4) {
    float4 s = (mip3(p, rp, o1, r1, o2, r2, o3) + mip3(p + 8 * S, rp, o1 + 4 * S, r1, o2 + 2 * S, r2, o3 + S)) +
               (mip3(p + 8 * rp, rp, o1 + 4 * r1, r1, o2 + 2 * r2, r2, o3 + r3) +
                mip3(p + 8 * (rp + S), rp, o1 + 4 * (r1 + S), r1, o2 + 2 * (r2 + S), r2, o3 + r3 + S));
    *o4 = s;
    return s;
}

/* Levels l+1 .. l+depth from level l (n_in texels per side); off0..off4: the first texel of
   levels l .. l+4 within a face (those past l+depth unused). One work-item per texel (x, y) of
   face f at level l+depth: global id = (f * m + y) * m + x with m = 1 << lm. */
__kernel void mip_reduce(int n_in, int depth, int lm, int face_stride, int off0, int off1, int off2, int off3,
                         int off4, __global float4 *pyramid) {
    int g = get_global_id(0), m = 1 << lm;
    int x = g & (m - 1), y = (g >> lm) & (m - 1), f = g >> (2 * lm);
    __global float4 *face = pyramid + S * f * face_stride;
    int r0 = S * n_in, r1 = r0 >> 1, r2 = r0 >> 2, r3 = r0 >> 3;   /* row strides of levels l .. l+3 */
    /* level l+j: the first of this work-item's 2^(depth-j) x 2^(depth-j) texels (unused: level l+depth) */
    int b = 1 << depth;
    IN p = face + S * off0 + (y * r0 + x * S) * b;
    OUT o1 = face + S * off1 + (y * r1 + x * S) * (b >> 1);
    OUT o2 = face + S * off2 + (y * r2 + x * S) * (b >> 2);
    OUT o3 = face + S * off3 + (y * r3 + x * S) * (b >> 3);
    OUT o4 = face + S * off4 + (y * (r3 >> 1) + x * S) * (b >> 4);
    for (int k = 0; k < S; ++k) {
        if (depth == 1) mip1(p + k, r0, o1 + k);
        else if (depth == 2) mip2(p + k, r0, o1 + k, r1, o2 + k);
        else if (depth == 3) mip3(p + k, r0, o1 + k, r1, o2 + k, r2, o3 + k);
        else mip4(p + k, r0, o1 + k, r1, o2 + k, r2, o3 + k, r3, o4 + k);
    }
}
