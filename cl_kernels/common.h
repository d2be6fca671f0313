/* Shared definitions for every vsgl-cl kernel. OpenCL C 1.2, float32 only.

   Vector width: each program is built with -DVW=1|2|4|8|16. `real` is float (VW = 1) or
   floatVW, and every per-pixel formula is written once over `real`, so a CPU work-item shades VW
   pixels in SIMD lanes while a GPU runs VW = 1 (ARCHITECTURE.md, "Device portability").
   Per-light values stay scalar `float` and broadcast across the lanes. */
#ifndef VSGL_COMMON_H
#define VSGL_COMMON_H

#ifndef VW
#define VW 1
#endif

/* Effects (vsgl_cl.effects): 0 compiles a path out when the scene does not call for it. */
#ifndef HAVE_GLOSSY_RECEIVERS
#define HAVE_GLOSSY_RECEIVERS 1
#endif
#ifndef HAVE_DIFFUSE_LOBES
#define HAVE_DIFFUSE_LOBES 1
#endif
#ifndef HAVE_SPECULAR_LOBES
#define HAVE_SPECULAR_LOBES 1
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

#if VW == 1
typedef float real;
typedef int rmask;   /* the type of a comparison of two reals */
#define VLOAD(i, p) ((p)[i])
#define VSTORE(v, i, p) ((p)[i] = (v))
#define VLOAD_UCHAR(i, p) ((float)(p)[i])
#define RANY(m) (m)   /* a scalar comparison is 0 or 1: any() would test its sign bit */
#else
typedef CAT(float, VW) real;
typedef CAT(int, VW) rmask;
#define VLOAD(i, p) CAT(vload, VW)(i, p)
#define VSTORE(v, i, p) CAT(vstore, VW)(v, i, p)
#define VLOAD_UCHAR(i, p) CAT(convert_float, VW)(CAT(vload, VW)(i, p))
#define RANY(m) pm_any(m)
#endif

/* Every device function is forced inline (PoCL's own `inline` is only a hint): left to itself,
   PoCL 3.0/3.1 keeps large callees (shade_lobe, sg_hemi_factor) as calls that pass their structs
   (sg_frame: ~25 vectors) through the stack, and sg_shade ran 10-14% slower.
   -DVSGL_NO_FORCE_INLINE (with -cl-opt-disable) keeps them as calls, for the Oclgrind simulator
   (tests/test_oclgrind.py), whose interpreter lacks the intrinsics that inlining emits. */
#ifdef VSGL_NO_FORCE_INLINE
#define INLINE static inline
#else
#define INLINE __attribute__((always_inline)) inline
#endif

#include "pmath.h"

/* A 3-vector of VW lanes, structure-of-arrays. */
typedef struct { real x, y, z; } real3;

INLINE real3 r3(real x, real y, real z) { real3 v; v.x = x; v.y = y; v.z = z; return v; }
INLINE real3 r3s(float3 u) { return r3((real)(u.x), (real)(u.y), (real)(u.z)); }
INLINE real3 r3_add(real3 a, real3 b) { return r3(a.x + b.x, a.y + b.y, a.z + b.z); }
INLINE real3 r3_sub(real3 a, real3 b) { return r3(a.x - b.x, a.y - b.y, a.z - b.z); }
INLINE real3 r3_mul(real3 a, real s) { return r3(a.x * s, a.y * s, a.z * s); }
INLINE real3 r3_neg(real3 a) { return r3(-a.x, -a.y, -a.z); }
INLINE real r3_dot(real3 a, real3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

/* Is the view (unit v, toward the viewer) in front of the shading normal n? Behind it (an
   interpolated normal tilted away from the camera) nothing is reflected toward the viewer, as
   brdf_eval (ggx.h) and the reference have it. Within VIEW_BEHIND_MAX of the horizon the view
   still counts as in front, where the glossy terms clamp n.v (sg.h SG_WZ_MIN, §7 #11): float32
   rounding of n.v near 0 then switches nothing off. */
#define VIEW_BEHIND_MAX 1e-6f
INLINE rmask view_in_front(real3 n, real3 v) { return r3_dot(n, v) >= -VIEW_BEHIND_MAX; }
INLINE real3 r3_cross(real3 a, real3 b) {
    return r3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
INLINE real3 r3_select(real3 a, real3 b, rmask c) {
    return r3(pm_select(a.x, b.x, c), pm_select(a.y, b.y, c), pm_select(a.z, b.z, c));
}
/* Unit vector, or `fallback` where the vector is (numerically) zero: no 0/0. */
INLINE real3 r3_normalize_or(real3 v, real3 fallback) {
    real l2 = r3_dot(v, v);
    real3 n = r3_mul(v, pm_rsqrt(pm_max(l2, FLT_MIN)));
    return r3_select(n, fallback, l2 <= FLT_MIN);
}
/* Load / store VW consecutive entries of three SoA planes of `n` floats each. */
INLINE real3 r3_load(int i, int n, __global const float *a) {
    return r3(VLOAD(i, a), VLOAD(i, a + n), VLOAD(i, a + 2 * n));
}
INLINE void r3_store(real3 v, int i, int n, __global float *a) {
    VSTORE(v.x, i, a); VSTORE(v.y, i, a + n); VSTORE(v.z, i, a + 2 * n);
}

/* GGX alpha floor: alpha^4 = 2^-124 stays a normal float (VSGL_MATH.md §1.9, §7 #14). */
#define ALPHA_MIN 4.656612873077393e-10f

/* Light types in the packed light table (vsgl_cl/direct.py writes the same codes). */
#define LIGHT_SPOT 0
#define LIGHT_POINT 1
#define LIGHT_DIRECTIONAL 2

/* One light = 4 float4: (type, cutoff_rad, beam_rad, 0), (position, 0), (axis, 0), (intensity, 0).
   Spot/point: intensity in W/sr. Directional: axis is the travel direction, intensity is E [W/m^2]. */
#define LIGHT_STRIDE 4

/* One material = 2 float4: (rho_d.rgb, alpha), (k_s.rgb, smith) with smith 1 = separable. */
#define MATERIAL_STRIDE 2

/* Per-pixel material, gathered lane by lane into reals (materials differ between pixels). */
typedef struct { real3 kd, ks; real alpha; rmask separable; rmask valid; } real_material;

INLINE real_material load_materials(__global const float4 *materials, __global const int *material, int i) {
    float kr[VW], kg[VW], kb[VW], sr[VW], sg[VW], sb[VW], al[VW], se[VW], va[VW];
    for (int j = 0; j < VW; ++j) {
        int m = material[i * VW + j];
        float4 a = m >= 0 ? materials[MATERIAL_STRIDE * m] : (float4)(0.0f, 0.0f, 0.0f, 1.0f);
        float4 b = m >= 0 ? materials[MATERIAL_STRIDE * m + 1] : (float4)(0.0f);
        kr[j] = a.x; kg[j] = a.y; kb[j] = a.z; al[j] = a.w;
        sr[j] = b.x; sg[j] = b.y; sb[j] = b.z; se[j] = b.w; va[j] = m >= 0 ? 1.0f : 0.0f;
    }
    real_material r;
    r.kd = r3(VLOAD(0, kr), VLOAD(0, kg), VLOAD(0, kb));
    r.ks = r3(VLOAD(0, sr), VLOAD(0, sg), VLOAD(0, sb));
    r.alpha = pm_max(VLOAD(0, al), ALPHA_MIN);
    r.separable = VLOAD(0, se) > 0.5f;
    r.valid = VLOAD(0, va) > 0.5f;
    return r;
}

#endif
