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

/* One level down: each output texel is the sum of its 2x2 children (sums stay linear, §3.2). */
__kernel void mip_reduce(int n_out, int face_stride, int off_in, int off_out, __global float4 *pyramid) {
    int x = get_global_id(0), y = get_global_id(1), f = get_global_id(2);
    int n_in = 2 * n_out;
    __global float4 *base = pyramid + MOMENT_STRIDE * f * face_stride;
    __global float4 *a = base + MOMENT_STRIDE * (off_in + (2 * y) * n_in + 2 * x);
    __global float4 *b = a + MOMENT_STRIDE * n_in;
    __global float4 *o = base + MOMENT_STRIDE * (off_out + y * n_out + x);
    for (int k = 0; k < MOMENT_STRIDE; ++k)
        o[k] = (a[k] + a[MOMENT_STRIDE + k]) + (b[k] + b[MOMENT_STRIDE + k]);
}
