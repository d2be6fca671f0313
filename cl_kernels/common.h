/* Shared definitions for every vsgl-cl kernel. OpenCL C 1.2, float32 only.
   Constants are named here once, each with the reason for its value (VSGL_MATH.md §1.9). */
#ifndef VSGL_COMMON_H
#define VSGL_COMMON_H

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

inline float3 load3(__global const float *a, int i) { return vload3(i, a); }
inline void store3(__global float *a, int i, float3 v) { vstore3(v, i, a); }

/* Unit vector, or 0 for a zero vector (no 0/0). */
inline float3 safe_normalize(float3 v) {
    float l2 = dot(v, v);
    return l2 > FLT_MIN ? v * rsqrt(l2) : (float3)(0.0f);
}

#endif
