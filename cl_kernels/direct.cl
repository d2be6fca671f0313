/* Direct light from spot, point and directional lights with Embree visibility
   (vsgl_cl/direct.py). Each work-item shades VW pixels; G-buffer planes are SoA of `npix`
   (a multiple of VW) floats each. */
#include "common.h"
#include "ggx.h"

/* Linear-in-angle spot falloff: 1 inside the beam, 0 outside the cutoff (SCENE_FORMAT.md). */
INLINE real spot_falloff(real cos_theta, float cutoff, float beam) {
    real theta = acos(pm_clamp(cos_theta, -1.0f, 1.0f));
    if (cutoff > beam) return pm_clamp((cutoff - theta) / (cutoff - beam), 0.0f, 1.0f);
    return pm_select((real)0.0f, (real)1.0f, theta <= cutoff);
}

__kernel void direct_light(int npix, int nlights,
                           __global const float *position, __global const float *normal,
                           __global const float *view, __global const int *material,
                           __global const float4 *materials, __global const float4 *lights,
                           __global const float *visibility, __global float *out) {
    int i = get_global_id(0);
    if (i * VW >= npix) return;
    real_material m = load_materials(materials, material, i);
    real3 x = r3_load(i, npix, position), n = r3_load(i, npix, normal), wo = r3_load(i, npix, view);
    real3 sum = r3(0.0f, 0.0f, 0.0f);
    for (int l = 0; l < nlights; ++l) {
        real vis = VLOAD(i, visibility + l * npix);
        float4 h = lights[LIGHT_STRIDE * l];
        float3 lp = lights[LIGHT_STRIDE * l + 1].xyz, axis = lights[LIGHT_STRIDE * l + 2].xyz;
        float3 inten = lights[LIGHT_STRIDE * l + 3].xyz;
        int type = (int)h.x;
        real3 wi;
        real e;   /* irradiance on a plane facing the light, per unit intensity */
        if (type == LIGHT_DIRECTIONAL) {
            wi = r3s(-axis);
            e = (real)1.0f;
        } else {
            real3 d = r3_sub(r3s(lp), x);
            real d2 = pm_max(r3_dot(d, d), FLT_MIN);
            wi = r3_mul(d, pm_rsqrt(d2));
            real fall = type == LIGHT_SPOT ? spot_falloff(-r3_dot(wi, r3s(axis)), h.y, h.z) : (real)1.0f;
            e = fall / d2;
        }
        real cosi = pm_max(r3_dot(n, wi), 0.0f);
        real3 f = brdf_eval(m, n, wi, wo);
        real s = e * cosi * vis;   /* <= 1 / FLT_MIN: finite */
        /* I / d^2 passes FLT_MAX for a light ~1e-8 from a surface (any valid intensity): the
           irradiance saturates there, so f * E is never 0 * inf (a black channel, NaN) */
        sum = r3_add(sum, r3(f.x * pm_min(s * inten.x, FLT_MAX), f.y * pm_min(s * inten.y, FLT_MAX),
                             f.z * pm_min(s * inten.z, FLT_MAX)));
    }
    /* radiance beyond FLT_MAX saturates there, as in sg_shading.cl (sums of non-negative terms) */
    real ok = pm_select((real)0.0f, (real)1.0f, m.valid);
    r3_store(r3(pm_min(sum.x, FLT_MAX) * ok, pm_min(sum.y, FLT_MAX) * ok, pm_min(sum.z, FLT_MAX) * ok), i, npix, out);
}
