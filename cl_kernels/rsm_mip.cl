/* The RSM moment pyramid (VSGL_MATH.md §3.1-3.2, §3.5). rsm_moments: VW texels per work-item
   (common.h lanes); mip_reduce: one pyramid block per work-item.

   Input, per texel (vsgl_cl/pyramid.py packs it from the Embree RSM), VPL_STRIDE float4:
     (y, A_p) (n_p, alpha) (w_l, separable) (P_d, 0) (P_s, 0)
   Output, per pyramid texel, MOMENT_STRIDE float4 (moments.h) over the texel's block:
     (P_d, M_d) (D_d, w_d) (mu_d, 0) | (P_s, M_s) (D_s, w_s) (mu_s, 0)
   with weights w_d = s (P_d.r + P_d.g + P_d.b) (and w_s) at level 0, s = wscale, positions y - o relative to the light's
   local origin o, D = sum w r xi (§3.1), mu the weighted mean of y - o and M the central second
   moment. A texel's M is w A_p/6, the trace of its square footprint's covariance (2 x A_p/12), so
   a single texel's VSGL has the per-axis variance A_p/12 of its own patch instead of 0 (the §3.5
   floor). Pyramid layout: face f, level l, row y, column x at
   f * face_stride + level_offset(l) + y * (N >> l) + x. */
#include "common.h"
#include "sg.h"
#include "moments.h"

#define VPL_STRIDE 5

/* PoCL's float3 dot(): (x x' + y y') + z z', unfused. Lanes (VW > 1)
   compute it the same way, so their moments equal the VW = 1 build's bit for bit there. */
INLINE real lane_dot(real3 a, real3 b) {
#if VW == 1
    return dot((float3)(a.x, a.y, a.z), (float3)(b.x, b.y, b.z));
#else
    real xx = a.x * b.x, yy = a.y * b.y, zz = a.z * b.z;
    return (xx + yy) + zz;
#endif
}

/* PoCL's float3 length() (libclc's): sqrt(dot) with the vector rescaled by 2^86 where dot < FLT_MIN
   and by 2^-65 where it overflows. */
INLINE real lane_length(real3 a) {
#if VW == 1
    return length((float3)(a.x, a.y, a.z));
#else
    real l2 = lane_dot(a, a), l = pm_sqrt(l2);
    /* l2 = +inf by its bits: a finite-math build (fast_math) may assume no float compares equal to it */
    rmask inf = (PM_AS_INTS(l2) & 0x7FFFFFFF) >= 0x7F800000;
    if (RANY(l2 < FLT_MIN || inf)) {   /* rare: the 2^-65 square is denormal, ~2x slower */
        real3 s = r3_mul(a, 0x1.0p+86f), b = r3_mul(a, 0x1.0p-65f);
        real big = pm_select(l, pm_sqrt(lane_dot(b, b)) * 0x1.0p+65f, inf);
        l = pm_select(big, pm_sqrt(lane_dot(s, s)) * 0x1.0p-86f, l2 < FLT_MIN);
    }
    return l;
#endif
}

/* Specular VPL lobe (§2.4): axis reflect(-w_i, m) about the dominant visible normal m
   (Dupuy & Benyoub 2023), sharpness (2/alpha^2 - 2) m_z / (4 |w_i.m|), both capped at 2^41. */
INLINE void specular_lobe(real3 n, real3 wi, real alpha, real3 *axis, real *lam) {
    real a2 = alpha * alpha;
    real wz = lane_dot(n, wi);
    real3 wxy = r3(wi.x - wz * n.x, wi.y - wz * n.y, wi.z - wz * n.z);
    real xy2 = pm_max(lane_dot(wxy, wxy), 0.0f);
    real t = pm_sqrt(a2 * xy2 + wz * wz);
    /* t + wz cancels for wz < 0: use alpha^2 |w_xy|^2 / (t - wz) there (§7 #12) */
    real tz = pm_select(a2 * xy2 / pm_max(t - wz, FLT_MIN), t + wz, wz >= 0.0f);
    real3 m = r3(a2 * wxy.x + tz * n.x, a2 * wxy.y + tz * n.y, a2 * wxy.z + tz * n.z);
    real ml = lane_length(m);
    m = r3_select(n, r3(m.x / ml, m.y / ml, m.z / ml), ml > FLT_MIN);
    real wm = lane_dot(wi, m);
    *axis = r3(2.0f * wm * m.x - wi.x, 2.0f * wm * m.y - wi.y, 2.0f * wm * m.z - wi.z);
    real lh = pm_min(2.0f / a2 - 2.0f, SG_LAMBDA_MAX);
    *lam = pm_min(lh * lane_dot(m, n) / pm_max(4.0f * pm_fabs(wm), FLT_MIN), SG_LAMBDA_MAX);
}

/* Level-0 moments, VW consecutive texels of face f per work-item (lanes; common.h): the specular
   lobe and its Banerjee axis length (the cost) run in `real` lanes, the records are read and
   written per lane. Lanes past the face's last texel compute its copy and store nothing. 1-D:
   global id = f * items + i with items = ceil(texels_per_face / VW), so the host picks the local
   size (device.Runtime.local_size; PoCL's own choice ran one work-group, one core). */
__kernel void rsm_moments(int texels_per_face, int face_stride, float wscale, __global const float4 *vpl,
                          __global const float4 *origins, __global float4 *pyramid) {
    int items = (texels_per_face + VW - 1) / VW, g = get_global_id(0);
    int f = g / items, t0 = (g - f * items) * VW;
    int lanes = min(VW, texels_per_face - t0);
    __global const float4 *v = vpl + VPL_STRIDE * (f * texels_per_face + t0);
#if HAVE_SPECULAR_LOBES
    float nx[VW], ny[VW], nz[VW], wx[VW], wy[VW], wz[VW], al[VW];
    for (int j = 0; j < VW; ++j) {
        __global const float4 *r = v + VPL_STRIDE * min(j, lanes - 1);
        nx[j] = r[1].x; ny[j] = r[1].y; nz[j] = r[1].z;
        wx[j] = r[2].x; wy[j] = r[2].y; wz[j] = r[2].z;
        al[j] = pm_max(r[1].w, ALPHA_MIN);
    }
    real3 axis;
    real lam;
    specular_lobe(r3(VLOAD(0, nx), VLOAD(0, ny), VLOAD(0, nz)), r3(VLOAD(0, wx), VLOAD(0, wy), VLOAD(0, wz)),
                  VLOAD(0, al), &axis, &lam);
    float rs[VW], ax[VW], ay[VW], az[VW];
    VSTORE(vmf_sharpness_to_axis_length(lam), 0, rs);
    VSTORE(axis.x, 0, ax); VSTORE(axis.y, 0, ay); VSTORE(axis.z, 0, az);
#endif
    float3 org = origins[f].xyz;
    __global float4 *o = pyramid + MOMENT_STRIDE * (f * face_stride + t0);
    for (int j = 0; j < lanes; ++j, v += VPL_STRIDE, o += MOMENT_STRIDE) {
        float3 y = v[0].xyz - org, n = v[1].xyz;
        float area = v[0].w;
        float3 pd = v[3].xyz, ps = v[4].xyz;
        float wd = wscale * (pd.x + pd.y + pd.z), ws = wscale * (ps.x + ps.y + ps.z);   /* moments.h */
        float q = area * (1.0f / 6.0f);
#if HAVE_DIFFUSE_LOBES
        o[DIFFUSE_BASE] = (float4)(pd, wd * q);
        o[DIFFUSE_BASE + 1] = (float4)(wd * SG_LAMBERT_AXIS_LENGTH * n, wd);
        o[DIFFUSE_BASE + 2] = (float4)(y, 0.0f);
#endif
#if HAVE_SPECULAR_LOBES
        o[SPECULAR_BASE] = (float4)(ps, ws * q);
        o[SPECULAR_BASE + 1] = (float4)(ws * rs[j] * (float3)(ax[j], ay[j], az[j]), ws);
        o[SPECULAR_BASE + 2] = (float4)(y, 0.0f);
#endif
    }
}

/* The reduction (§3.2, §3.5): a level-l texel is the Chan merge (moments.h) of its 2x2 children,
   in the order (0, 0) (0, 1) (1, 0) (1, 1). One launch reduces `depth` (1-3) levels: each
   work-item merges the 2^depth x 2^depth block of level l under its level-(l + depth) texel and
   writes every level in between from private blocks, so intermediate levels are never read back
   and the small top levels cost no launches of their own; every level is the same as with one
   level per launch, bit for bit. A helper does whole records (all lobe kinds in lanes, moments.h):
   p and the o's point at them; rp, r1.. are row strides in float4. Reads (level l) and writes
   (levels l+1..) never overlap: restrict. */
#define S MOMENT_STRIDE
#define IN __global const float4 *restrict
#define OUT __global float4 *restrict
INLINE mrec mip1(IN p, int rp, OUT o1) {
    return store_rec(o1, merge4(load_rec(p), load_rec(p + S), load_rec(p + rp), load_rec(p + rp + S)));
}
INLINE mrec mip2(IN p, int rp, OUT o1, int r1, OUT o2) {
    return store_rec(o2, merge4(mip1(p, rp, o1), mip1(p + 2 * S, rp, o1 + S),
                                mip1(p + 2 * rp, rp, o1 + r1), mip1(p + 2 * (rp + S), rp, o1 + r1 + S)));
}
INLINE mrec mip3(IN p, int rp, OUT o1, int r1, OUT o2, int r2, OUT o3) {
    return store_rec(o3, merge4(mip2(p, rp, o1, r1, o2), mip2(p + 4 * S, rp, o1 + 2 * S, r1, o2 + S),
                                mip2(p + 4 * rp, rp, o1 + 2 * r1, r1, o2 + r2),
                                mip2(p + 4 * (rp + S), rp, o1 + 2 * (r1 + S), r1, o2 + r2 + S)));
}

/* Levels l+1 .. l+depth (depth 1-3) from level l (n_in texels per side); off0..off3: the first
   texel of levels l .. l+3 within a face (those past l+depth unused). One work-item per texel (x, y) of
   face f at level l+depth: global id = (f * m + y) * m + x with m = 1 << lm.
   vec_type_hint(float4): the work-item's own vector merges (float8 lanes with both lobe kinds) are
   its vector work. Without it Intel's CPU runtime vectorised 16 work-items together, every strided
   float4 read a gather: the raw sums ran 1.7x slower (0.32 against 0.19 ms at 128^2), the merges
   1.7x too (0.27 against 0.16 ms; a float8 hint 0.16). PoCL and Oclgrind ignore the hint. */
__kernel __attribute__((vec_type_hint(float4)))
void mip_reduce(int n_in, int depth, int lm, int face_stride, int off0, int off1, int off2, int off3,
                __global float4 *pyramid) {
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
    if (depth == 1) mip1(p, r0, o1);
    else if (depth == 2) mip2(p, r0, o1, r1, o2);
    else mip3(p, r0, o1, r1, o2, r2, o3);
}
