/* The VPL baseline (VSGL_MATH.md §8.1): every RSM texel is a point light with the exact
   reflected intensity I_p(w) = (P_d/pi + P_s f_s(w_l, w)) max(n_p.w, 0) (§2.3, F = 1), gathered
   with the exact receiver BRDF and no visibility. Each work-item shades VW pixels.
   1/d^2 becomes 1/(d^2 + A_p/pi): the on-axis irradiance of a disc of the texel's footprint
   area A_p, equal to 1/d^2 beyond a few patch radii and bounded at d = 0 (the §8.2 patch view
   of a texel; vsgl_cl/vpl.py reports its bias). VPL records as in rsm_mip.cl.
   VPLs [p0, p1) are gathered per launch and added to the outputs when `accumulate` is set; with
   `visibility` non-zero, vis[(p - p0) * npix + pixel] (1 visible, 0 occluded, from Embree) masks
   each pixel-VPL pair (method "vpl_visibility"). */
#include "common.h"
#include "ggx.h"

#define VPL_STRIDE 5

__kernel void vpl_gather(int npix, int p0, int p1, int visibility, int accumulate,
                         __global const float *position, __global const float *normal,
                         __global const float *view, __global const int *material,
                         __global const float4 *materials, __global const float4 *vpl,
                         __global const uchar *vis, __global float *out_diffuse, __global float *out_glossy) {
    int i = get_global_id(0);
    if (i * VW >= npix) return;
    real_material m = load_materials(materials, material, i);
    real3 x = r3_load(i, npix, position), n = r3_load(i, npix, normal), wo = r3_load(i, npix, view);
    real3 sum_d = r3(0.0f, 0.0f, 0.0f), sum_s = sum_d;
    /* as sg_shade: the receiver's glossy term only where some lane's k_s keeps it, no VPL at all
       where no lane's rho_d or k_s does (for valid input the sums are finite, so the store's
       products with 0 are +0 either way) */
    int need_d = RANY(m.kd.x + m.kd.y + m.kd.z > 0.0f), need_s = RANY(m.ks.x + m.ks.y + m.ks.z > 0.0f);
    for (int p = p0; p < (need_d | need_s ? p1 : p0); ++p) {
        __global const float4 *v = vpl + VPL_STRIDE * p;
        float3 pd = v[3].xyz, ps = v[4].xyz;
        if (pd.x + pd.y + pd.z + ps.x + ps.y + ps.z <= 0.0f) continue;
        float4 y = v[0], np = v[1], wl = v[2];
        real3 dv = r3_sub(r3s(y.xyz), x);
        real d2 = r3_dot(dv, dv);
        real3 w = r3_mul(dv, pm_rsqrt(pm_max(d2, FLT_MIN)));    /* from x toward the VPL */
        real g = pm_max(r3_dot(n, w), 0.0f) / pm_max(d2 + y.w * M_1_PI_F, FLT_MIN);   /* raw (A_p = 0) at d = 0: 0 */
        if (visibility) g *= VLOAD_UCHAR(i, vis + (size_t)(p - p0) * npix);
        real3 wback = r3_neg(w);
        real cos_p = pm_max(r3_dot(r3s(np.xyz), wback), 0.0f);
#if HAVE_SPECULAR_LOBES
        real fsp = ggx_specular(r3s(np.xyz), r3s(wl.xyz), wback, (real)pm_max(np.w, ALPHA_MIN),
                                (rmask)(wl.w > 0.5f ? -1 : 0));
#else
        real fsp = 0.0f;
#endif
        /* I_p(-w) / (P) x cos / d^2. Radiance may pass FLT_MAX (a VPL next to the pixel) and
           saturates at the store; on the way no 0 * inf may make NaN: ed <= 1 / (pi FLT_MIN) is
           finite, es (fsp up to FLT_MAX times g) saturates, so a black channel of P gives 0; e
           may be +inf and saturates before the receiver's glossy lobe, which may be 0. */
        real ed = cos_p * M_1_PI_F * g, es = pm_min(cos_p * fsp * g, FLT_MAX);
        real3 e = r3(pd.x * ed + ps.x * es, pd.y * ed + ps.y * es, pd.z * ed + ps.z * es);
        sum_d = r3_add(sum_d, r3(e.x * M_1_PI_F, e.y * M_1_PI_F, e.z * M_1_PI_F));
#if HAVE_GLOSSY_RECEIVERS
        if (need_s) {
            real fr = ggx_specular(n, w, wo, m.alpha, m.separable);
            sum_s = r3_add(sum_s, r3(pm_min(e.x, FLT_MAX) * fr, pm_min(e.y, FLT_MAX) * fr,
                                     pm_min(e.z, FLT_MAX) * fr));
        }
#endif
    }
    real ok = pm_select((real)0.0f, (real)1.0f, m.valid & view_in_front(n, wo));
    real3 d = r3(m.kd.x * pm_min(sum_d.x, FLT_MAX) * ok, m.kd.y * pm_min(sum_d.y, FLT_MAX) * ok,
                 m.kd.z * pm_min(sum_d.z, FLT_MAX) * ok);   /* finite: 0 * sum is 0 */
    real3 s = r3(m.ks.x * pm_min(sum_s.x, FLT_MAX) * ok, m.ks.y * pm_min(sum_s.y, FLT_MAX) * ok,
                 m.ks.z * pm_min(sum_s.z, FLT_MAX) * ok);
    if (accumulate) d = r3_add(d, r3_load(i, npix, out_diffuse));   /* launches' sums saturate too */
    r3_store(r3(pm_min(d.x, FLT_MAX), pm_min(d.y, FLT_MAX), pm_min(d.z, FLT_MAX)), i, npix, out_diffuse);
#if HAVE_GLOSSY_RECEIVERS   /* otherwise out_glossy is NULL: the AOV is not allocated */
    if (accumulate) s = r3_add(s, r3_load(i, npix, out_glossy));
    r3_store(r3(pm_min(s.x, FLT_MAX), pm_min(s.y, FLT_MAX), pm_min(s.z, FLT_MAX)), i, npix, out_glossy);
#endif
}
