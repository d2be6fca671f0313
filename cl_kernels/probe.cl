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

#include "sg.h"

/* Scalar SG functions by code (vsgl_cl/sgmath.py _OPS): out = op(a, b). */
__kernel void probe_sg(int n, int op, __global const float *a, __global const float *b, __global float *out) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real x = VLOAD(i, a), y = VLOAD(i, b), r;
    switch (op) {
        case 0: r = sg_integral(x); break;
        case 1: r = sg_clamped_cosine_accurate(x, y); break;
        case 2: r = sg_clamped_cosine_cheap(x, y); break;
        case 3: r = sg_hemisphere_integral(x, y); break;
        case 4: r = vmf_hemisphere_fraction(x, y); break;
        case 5: r = vmf_sharpness_to_axis_length(x); break;
        case 6: r = vmf_axis_length_to_sharpness(x); break;
        case 8: r = sg_emission_at(sg_emission_of(y), x); break;
        case 9: r = sg_scaled_product(x, y); break;   /* amp x, Psi 2^64 y (SG_PSI_SCALE) */
        case 10: r = pm_erfc_scaled(x, pm_exp_neg(-(x * x)) * SG_PSI_SCALE, SG_PSI_SCALE); break;
        default: r = sg_expm1_over_x(x); break;
    }
    VSTORE(r, i, out);
}

__kernel void probe_sg_product(int n, __global const float *axis1, __global const float *lam1,
                               __global const float *axis2, __global const float *lam2,
                               __global float *axis, __global float *lam, __global float *log_a) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real3 ax;
    real l, la;
    real3 a1 = r3_load(i, n, axis1);
    sg_product(a1, VLOAD(i, lam1), r3_load(i, n, axis2), VLOAD(i, lam2), a1, &ax, &l, &la);
    r3_store(ax, i, n, axis);
    VSTORE(l, i, lam);
    VSTORE(la, i, log_a);
}

/* out = int G1 G2 dw: exact (approx = 0) or Iwasaki's approximation (approx = 1). */
__kernel void probe_sg_product_integral(int n, int approx, __global const float *axis1, __global const float *lam1,
                                        __global const float *axis2, __global const float *lam2, __global float *out) {
    int i = get_global_id(0);
    if (i * VW >= n) return;
    real3 a1 = r3_load(i, n, axis1), a2 = r3_load(i, n, axis2);
    real l1 = VLOAD(i, lam1), l2 = VLOAD(i, lam2);
    VSTORE(approx ? sg_product_integral_approx(a1, l1, a2, l2) : sg_product_integral(a1, l1, a2, l2), i, out);
}
