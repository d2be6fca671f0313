/* Direct light from spot, point and directional lights, with Embree visibility
   (vsgl_cl/direct.py). One work-item per pixel. */
#include "common.h"
#include "ggx.h"

/* Linear-in-angle spot falloff: 1 inside the beam, 0 outside the cutoff (SCENE_FORMAT.md). */
inline float spot_falloff(float cos_theta, float cutoff, float beam) {
    float theta = acos(clamp(cos_theta, -1.0f, 1.0f));
    float lin = clamp((cutoff - theta) / fmax(cutoff - beam, FLT_MIN), 0.0f, 1.0f);
    return cutoff > beam ? lin : (theta <= cutoff ? 1.0f : 0.0f);
}

__kernel void direct_light(int npix, int nlights,
                           __global const float *position, __global const float *normal,
                           __global const float *view, __global const int *material,
                           __global const float4 *materials, __global const float4 *lights,
                           __global const float *visibility, __global float *out) {
    int i = get_global_id(0);
    if (i >= npix) return;
    int m = material[i];
    float3 sum = (float3)(0.0f);
    if (m >= 0) {
        float3 x = load3(position, i), n = load3(normal, i), wo = load3(view, i);
        for (int l = 0; l < nlights; ++l) {
            float vis = visibility[l * npix + i];
            if (vis <= 0.0f) continue;
            float4 h = lights[LIGHT_STRIDE * l];
            float3 lp = lights[LIGHT_STRIDE * l + 1].xyz, axis = lights[LIGHT_STRIDE * l + 2].xyz;
            float3 inten = lights[LIGHT_STRIDE * l + 3].xyz;
            int type = (int)h.x;
            float3 wi;
            float3 e;   /* irradiance on a plane facing the light */
            if (type == LIGHT_DIRECTIONAL) {
                wi = -axis;
                e = inten;
            } else {
                float3 d = lp - x;
                float d2 = fmax(dot(d, d), FLT_MIN);
                wi = d * rsqrt(d2);
                float fall = type == LIGHT_SPOT ? spot_falloff(dot(-wi, axis), h.y, h.z) : 1.0f;
                e = inten * (fall / d2);
            }
            float cosi = dot(n, wi);
            if (cosi <= 0.0f) continue;
            sum += brdf_eval(materials, m, n, wi, wo) * e * (cosi * vis);
        }
    }
    store3(out, i, sum);
}
