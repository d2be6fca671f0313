/* Receiver BRDF f = rho_d/pi + k_s * D G2 / (4 |n.wi| |n.wo|), Fresnel = 1
   (SCENE_FORMAT.md "materials", VSGL_MATH.md §5.2). Isotropic GGX with alpha >= ALPHA_MIN. */
#ifndef VSGL_GGX_H
#define VSGL_GGX_H
#include "common.h"

/* GGX NDF D(h) = alpha^2 / (pi t^2), t = |n x h|^2 + alpha^2 (n.h)^2 (VSGL_MATH.md §5.2).
   |n x h|^2 replaces 1 - (n.h)^2, which cancels to 0 near the peak when alpha is tiny. */
INLINE real ggx_d(real3 n, real3 h, real a2) {
    real nh = r3_dot(n, h);
    real3 c = r3_cross(n, h);
    real t = pm_max(r3_dot(c, c) + a2 * nh * nh, FLT_MIN);
    real d = pm_min(a2 / (M_PI_F * t * t), FLT_MAX);
    return pm_select((real)0.0f, d, nh > 0.0f);
}

/* Smith "s" term sqrt(alpha^2 + (1 - alpha^2) u_z^2) (VSGL_MATH.md §5.2). */
INLINE real smith_s(real a2, real uz) { return pm_sqrt(a2 + (1.0f - a2) * uz * uz); }

/* Specular BRDF D G2 / (4 iz oz) with G2 folded in so nothing divides by a cosine:
   height-correlated: D / (2 (s_i oz + s_o iz)); separable: D / ((iz + s_i)(oz + s_o)). */
INLINE real ggx_specular(real3 n, real3 wi, real3 wo, real alpha, rmask separable) {
    real iz = r3_dot(n, wi), oz = r3_dot(n, wo);
    real a2 = alpha * alpha;
    real3 h = r3_normalize_or(r3_add(wi, wo), n);
    real d = ggx_d(n, h, a2);
    real si = smith_s(a2, iz), so = smith_s(a2, oz);
    real den = pm_select(2.0f * (si * oz + so * iz), (iz + si) * (oz + so), separable);
    real f = pm_min(d / pm_max(den, FLT_MIN), FLT_MAX);
    return pm_select((real)0.0f, f, iz > 0.0f && oz > 0.0f);
}

/* Full receiver BRDF (RGB) for per-lane materials; zero below either horizon. Without glossy
   receivers in the scene (vsgl_cl.effects) every k_s is 0 and the GGX term is compiled out. */
INLINE real3 brdf_eval(real_material m, real3 n, real3 wi, real3 wo) {
#if HAVE_GLOSSY_RECEIVERS
    real fs = ggx_specular(n, wi, wo, m.alpha, m.separable);
#else
    real fs = 0.0f;
#endif
    real up = pm_select((real)0.0f, (real)1.0f, r3_dot(n, wi) > 0.0f && r3_dot(n, wo) > 0.0f);
    return r3((m.kd.x * M_1_PI_F + m.ks.x * fs) * up, (m.kd.y * M_1_PI_F + m.ks.y * fs) * up,
              (m.kd.z * M_1_PI_F + m.ks.z * fs) * up);
}

#endif
