/* Elementwise entry points into the device's own functions (vsgl_cl.sgmath), built with the same
   VW as the shading kernels so tests probe exactly the code that shades. Arrays are SoA planes of
   `n` floats (a multiple of VW). */
#include "common.h"
#include "ggx.h"

__kernel void probe_brdf(int n, __global const float *nrm, __global const float *wi,
                         __global const float *wo, __global const float4 *materials,
                         __global const int *material, __global float *out) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real_material m = load_materials(materials, material, i);
    r3_store(brdf_eval(m, r3_load(i, n, nrm), r3_load(i, n, wi), r3_load(i, n, wo)), i, n, out);
}
