/* Layout of a moment-pyramid record (VSGL_MATH.md §3.1), shared by rsm_mip.cl and
   vsgl_generate.cl. One block of three float4 per lobe kind the scene calls for
   (vsgl_cl.effects): (P, Q) (D, 0) (Y, 0) = RGB flux sum, weighted squared norm of the position,
   weighted direction, weighted position, with weight w = P.r + P.g + P.b. The diffuse block
   comes first; a kind compiled out (HAVE_*_LOBES 0) has no block and reads as zero. */
#ifndef VSGL_MOMENTS_H
#define VSGL_MOMENTS_H
#include "common.h"

#if !HAVE_DIFFUSE_LOBES && !HAVE_SPECULAR_LOBES
#error "a moment pyramid needs at least one lobe kind"
#endif

#define LOBE_DIFFUSE 0
#define LOBE_SPECULAR 1
#define MOMENT_BLOCK 3
#define DIFFUSE_BASE 0
#define SPECULAR_BASE (MOMENT_BLOCK * HAVE_DIFFUSE_LOBES)
#define MOMENT_STRIDE (MOMENT_BLOCK * (HAVE_DIFFUSE_LOBES + HAVE_SPECULAR_LOBES))

/* Is lobe kind `lobe` in the record?  Its first float4 within the record. */
INLINE int lobe_present(int lobe) { return lobe == LOBE_DIFFUSE ? HAVE_DIFFUSE_LOBES : HAVE_SPECULAR_LOBES; }
INLINE int lobe_base(int lobe) { return lobe == LOBE_DIFFUSE ? DIFFUSE_BASE : SPECULAR_BASE; }

/* The lobe's weight w = P.r + P.g + P.b in a record in global memory (0 if compiled out). */
INLINE float record_weight(__global const float4 *rec, int lobe) {
    if (!lobe_present(lobe)) return 0.0f;
    float4 p = rec[lobe_base(lobe)];
    return p.x + p.y + p.z;
}

#endif
