/* Receiver BRDF f = rho_d/pi + k_s * D G2 / (4 |n.wi| |n.wo|), Fresnel = 1
   (SCENE_FORMAT.md "materials", VSGL_MATH.md §5.2). Isotropic GGX with alpha >= ALPHA_MIN. */
#ifndef VSGL_GGX_H
#define VSGL_GGX_H
#include "common.h"

/* GGX NDF D(h) = alpha^2 / (pi t^2), t = |n x h|^2 + alpha^2 (n.h)^2 (VSGL_MATH.md §5.2).
   |n x h|^2 replaces 1 - (n.h)^2, which cancels to 0 near the peak when alpha is tiny. */
inline float ggx_d(float3 n, float3 h, float a2) {
    float nh = dot(n, h);
    float3 c = cross(n, h);
    float t = fmax(dot(c, c) + a2 * nh * nh, FLT_MIN);
    float d = a2 / (M_PI_F * t * t);
    return nh > 0.0f ? fmin(d, FLT_MAX) : 0.0f;
}

/* Smith "s" term sqrt(alpha^2 + (1 - alpha^2) u_z^2) (VSGL_MATH.md §5.2). */
inline float smith_s(float a2, float uz) { return sqrt(a2 + (1.0f - a2) * uz * uz); }

/* Specular BRDF D G2 / (4 iz oz) with G2 folded in so nothing divides by a cosine:
   height-correlated: D / (2 (s_i oz + s_o iz)); separable: D / ((iz + s_i)(oz + s_o)). */
inline float ggx_specular(float3 n, float3 wi, float3 wo, float alpha, int separable) {
    float iz = dot(n, wi), oz = dot(n, wo);
    if (iz <= 0.0f || oz <= 0.0f) return 0.0f;
    float a2 = alpha * alpha;
    float3 h = safe_normalize(wi + wo);
    float d = ggx_d(n, h, a2);
    float si = smith_s(a2, iz), so = smith_s(a2, oz);
    float den = separable ? (iz + si) * (oz + so) : 2.0f * (si * oz + so * iz);
    return fmin(d / fmax(den, FLT_MIN), FLT_MAX);
}

/* Full receiver BRDF for a packed material (MATERIAL_STRIDE float4 per material). */
inline float3 brdf_eval(__global const float4 *materials, int m, float3 n, float3 wi, float3 wo) {
    float4 a = materials[MATERIAL_STRIDE * m], b = materials[MATERIAL_STRIDE * m + 1];
    if (dot(n, wi) <= 0.0f || dot(n, wo) <= 0.0f) return (float3)(0.0f);
    float fs = ggx_specular(n, wi, wo, fmax(a.w, ALPHA_MIN), b.w > 0.5f);
    return a.xyz * M_1_PI_F + b.xyz * fs;
}

#endif
