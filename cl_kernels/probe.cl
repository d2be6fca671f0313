/* Elementwise entry points into the device's own functions, so tests and vsgl_cl.sgmath probe
   exactly the code that shades. */
#include "common.h"
#include "ggx.h"

__kernel void probe_brdf(int n, __global const float *nrm, __global const float *wi,
                         __global const float *wo, __global const float4 *materials,
                         __global const int *material, __global float *out) {
    int i = get_global_id(0);
    if (i >= n) return;
    store3(out, i, brdf_eval(materials, material[i], load3(nrm, i), load3(wi, i), load3(wo, i)));
}
