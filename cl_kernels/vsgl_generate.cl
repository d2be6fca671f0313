/* VSGLs from the moment pyramid (VSGL_MATH.md §3.3-3.4, §4). Built with VW = 1: one VSGL per
   work-item. Pyramid layout and moment records as in rsm_mip.cl.

   Output, per VSGL, VSGL_STRIDE float4: (mu, var) (xi_d, lam_d) (c_d, 0) (xi_s, lam_s) (c_s, 0),
   the lobe axes being the directions light leaves in, c the peak intensity [W/sr]. */
#include "common.h"
#include "sg.h"
#include "moments.h"

#define VSGL_STRIDE 5
#define PART_DIFFUSE 1
#define PART_SPECULAR 2
/* Bias b of the FIS level rule (§4.1). 0 is the original-FIS equivalent of §4.3; the GPU Gems
   value 1 over-blurs and is unconfirmed [U]. */
#define FIS_LEVEL_BIAS 0.0f

typedef mrec moments;

INLINE moments load_moments(__global const float4 *pyr, int index) { return load_rec(pyr + MOMENT_STRIDE * index); }

/* sa a + sb b: the moments of the weighted mixture (Chan's merge, §3.5). */
INLINE moments mix_moments(moments a, moments b, float sa, float sb) {
    return merge4(scale_rec(a, sa), scale_rec(b, sb), zero_rec(), zero_rec());
}

INLINE float lobe_weight(moments r, int lobe) { return LV_BLOCK(r.d, lobe).w; }

INLINE float moment_weight(moments r, int parts) {
    return ((parts & PART_DIFFUSE) ? lobe_weight(r, LOBE_DIFFUSE) : 0.0f) +
           ((parts & PART_SPECULAR) ? lobe_weight(r, LOBE_SPECULAR) : 0.0f);
}

/* One lobe kind's block (P, M) (D, w) (mu, 0), as the first lobe of a record of its own. */
INLINE moments lobe_record(moments r, int lobe) {
    moments b = zero_rec();
    b.pm = LV_FIRST(LV_BLOCK(r.pm, lobe));
    b.d = LV_FIRST(LV_BLOCK(r.d, lobe));
    b.mu = LV_FIRST(LV_BLOCK(r.mu, lobe));
    return b;
}

/* moment_weight of a record in global memory (the pyramid descent reads only weights). */
INLINE float texel_weight(__global const float4 *rec, int parts) {
    return ((parts & PART_DIFFUSE) ? record_weight(rec, LOBE_DIFFUSE) : 0.0f) +
           ((parts & PART_SPECULAR) ? record_weight(rec, LOBE_SPECULAR) : 0.0f);
}

/* One lobe from its summed direction moment D and weight w (§3.3): axis, Banerjee sharpness, and
   the peak intensity c = P / int G so the lobe carries its flux P. A lobe with no weight is
   switched off. */
INLINE void write_lobe(float4 dw, float3 flux, float scale, __global float4 *out) {
    float k = W_BOOST(float, dw.w);   /* moments.h */
    float3 dir_moment = k * dw.xyz;
    float w = k * dw.w;
    /* |D| <= w for real moments; a switched-off lobe (w = 0) must not divide its D by FLT_MIN */
    float3 v = w > 0.0f ? dir_moment / w : (float3)(0.0f);
    float r = length(v);
    float3 axis = r > 0.0f ? v / r : (float3)(0.0f, 0.0f, 1.0f);
    float lam = w > 0.0f ? vmf_axis_length_to_sharpness(r) : 0.0f;
    float3 c = w > 0.0f ? flux * (scale / sg_integral(lam)) : (float3)(0.0f);
    out[0] = (float4)(axis, lam);
    out[1] = (float4)(c, 0.0f);
}

/* A VSGL from (filtered) moments (§3.3): mean and per-axis variance (trace / 2) of the position
   Gaussian of the lobes in `parts` (both: their blocks merged), positions relative to `origin`
   (§3.5). `scale` multiplies the flux (1 for mip and two-VSGL, the FIS estimator otherwise). */
INLINE void write_vsgl(moments r, float3 origin, float scale, int parts, __global float4 *out) {
    moments d = lobe_record(r, LOBE_DIFFUSE), s = lobe_record(r, LOBE_SPECULAR), z = zero_rec();
    moments m = merge4((parts & PART_DIFFUSE) ? d : z, (parts & PART_SPECULAR) ? s : z, z, z);
    float4 pm = LV_LO(m.pm), mu = LV_LO(m.mu);
    float k = W_BOOST(float, LV_LO(m.d).w), w = k * LV_LO(m.d).w;   /* moments.h */
    /* a division, not a reciprocal: 1/w overflows for w below 2^-128, M/w does not */
    float var = w > 0.0f ? pm_max(0.5f * ((k * pm.w) / w), 0.0f) : 0.0f;
    out[0] = (float4)(origin + mu.xyz, var);
    float4 off = (float4)(0.0f);
    write_lobe((parts & PART_DIFFUSE) ? LV_BLOCK(r.d, LOBE_DIFFUSE) : off, LV_BLOCK(r.pm, LOBE_DIFFUSE).xyz, scale, out + 1);
    write_lobe((parts & PART_SPECULAR) ? LV_BLOCK(r.d, LOBE_SPECULAR) : off, LV_BLOCK(r.pm, LOBE_SPECULAR).xyz, scale,
               out + 3);
}

/* "mip": every texel of one level is a VSGL (§3.2). */
__kernel void generate_mip(int n_level, int face_stride, int off_level, int parts,
                           __global const float4 *pyr, __global const float4 *origins,
                           __global float4 *out) {
    int k = get_global_id(0);
    int per_face = n_level * n_level;
    int f = k / per_face, t = k - f * per_face;
    moments r = load_moments(pyr, f * face_stride + off_level + t);
    write_vsgl(r, origins[f].xyz, 1.0f, parts, out + VSGL_STRIDE * k);
}

/* "two": one diffuse and one specular VSGL per light, reduced over all of its faces (the
   poster's variant, §3.4). The faces of a light share one origin, so their moments merge. */
__kernel void generate_two(int face_stride, int off_top, __global const int *light_faces,
                           __global const float4 *pyr, __global const float4 *origins,
                           __global float4 *out) {
    int k = get_global_id(0);
    int l = k / 2, part = (k & 1) ? PART_SPECULAR : PART_DIFFUSE;
    int f0 = light_faces[2 * l], nf = light_faces[2 * l + 1];
    moments r = load_moments(pyr, f0 * face_stride + off_top);
    for (int f = f0 + 1; f < f0 + nf; ++f) r = mix_moments(r, load_moments(pyr, f * face_stride + off_top), 1.0f, 1.0f);
    write_vsgl(r, origins[f0].xyz, 1.0f, part, out + VSGL_STRIDE * k);
}

/* Van der Corput radical inverse in base 2: the second Hammersley coordinate. */
INLINE float radical_inverse(uint k) {
    k = (k << 16) | (k >> 16);
    k = ((k & 0x00ff00ffu) << 8) | ((k & 0xff00ff00u) >> 8);
    k = ((k & 0x0f0f0f0fu) << 4) | ((k & 0xf0f0f0f0u) >> 4);
    k = ((k & 0x33333333u) << 2) | ((k & 0xccccccccu) >> 2);
    k = ((k & 0x55555555u) << 1) | ((k & 0xaaaaaaaau) >> 1);
    return (float)(k >> 8) * (1.0f / 16777216.0f);
}

/* Choose between weights a and b with u in [0, 1), rescaling u to [0, 1) inside the choice
   (hierarchical sample warping keeps the pattern stratified). Returns 1 for b. */
INLINE int warp_choice(float a, float b, float *u) {
    float s = a + b;
    float x = *u * s;
    int pick_b = !(x < a) && b > 0.0f;
    *u = pick_b ? (x - a) / b : x / pm_max(a, FLT_MIN);
    *u = pm_clamp(*u, 0.0f, 0x1.fffffep-1f);
    return pick_b;
}

/* "fis" (mode 0) and "modified_fis" (mode 1): `count` centres from a fixed Hammersley pattern
   warped to pdf ~ texel weight, so a still scene gives the same VSGLs every frame (§4.2, §4.4);
   kernel level from the pdf at the centre (FIS, §4.1) or from the weight integrated over the
   kernel (modified FIS, §4.3); moments lerped between the two nearest levels (§3.2). */
__kernel void generate_fis(int count, int mode, int levels, int nfaces, int face_stride,
                           __global const int *level_offsets, int parts, __global const float4 *pyr,
                           __global const float4 *origins, __global float4 *out) {
    int k = get_global_id(0);
    if (k >= count) return;
    int top = levels - 1, off_top = level_offsets[top];
    float total = 0.0f;
    for (int f = 0; f < nfaces; ++f) total += moment_weight(load_moments(pyr, f * face_stride + off_top), parts);
    __global float4 *o = out + VSGL_STRIDE * k;
    if (!(total > 0.0f)) {
        for (int j = 0; j < VSGL_STRIDE; ++j) o[j] = (float4)(0.0f, 0.0f, j == 1 || j == 3 ? 1.0f : 0.0f, 0.0f);
        o[0] = (float4)(origins[0].xyz, 0.0f);
        return;
    }
    float ux = ((float)k + 0.5f) / (float)count, uy = radical_inverse((uint)k);
    /* face by its total weight */
    int face = 0;
    float acc = 0.0f, x = ux * total;
    for (int f = 0; f < nfaces; ++f) {
        float wf = moment_weight(load_moments(pyr, f * face_stride + off_top), parts);
        if (wf > 0.0f && (x < acc + wf || f == nfaces - 1)) { face = f; ux = pm_clamp((x - acc) / wf, 0.0f, 0x1.fffffep-1f); break; }
        acc += wf;
    }
    int base = face * face_stride;
    /* descend the pyramid: rows by uy, then columns by ux */
    int px = 0, py = 0;
    for (int l = top - 1; l >= 0; --l) {
        int n = 1 << (top - l);
        int cx = 2 * px, cy = 2 * py;
        __global const float4 *row0 = pyr + MOMENT_STRIDE * (base + level_offsets[l] + cy * n + cx);
        __global const float4 *row1 = row0 + MOMENT_STRIDE * n;
        float w00 = texel_weight(row0, parts), w01 = texel_weight(row0 + MOMENT_STRIDE, parts);
        float w10 = texel_weight(row1, parts), w11 = texel_weight(row1 + MOMENT_STRIDE, parts);
        int r = warp_choice(w00 + w01, w10 + w11, &uy);
        int c = r ? warp_choice(w10, w11, &ux) : warp_choice(w00, w01, &ux);
        px = cx + c;
        py = cy + r;
    }
    /* kernel level */
    float inv_n = 1.0f / (float)count;
    float lev;
    int n0 = 1 << top;
    float w0 = moment_weight(load_moments(pyr, base + py * n0 + px), parts);
    if (mode == 0) {
        /* a division, not FLT_MIN-guarded: a dim light's level-0 weights are subnormal */
        lev = w0 > 0.0f ? 0.5f * log2(total * inv_n / w0) + FIS_LEVEL_BIAS : (float)top;
    } else {
        /* F(l) = weight inside the level-l kernel / total; find F(l) <= 1/N < F(l+1) (§4.3) */
        float fl = w0 / total;
        lev = fl >= inv_n ? 0.0f : (float)top;
        for (int l = 0; l < top && fl < inv_n; ++l) {
            int nl = n0 >> (l + 1);
            float fn = moment_weight(load_moments(pyr, base + level_offsets[l + 1] + (py >> (l + 1)) * nl + (px >> (l + 1))), parts) / total;
            if (fn >= inv_n) {
                lev = (float)l + log(inv_n / fl) / log(fn / pm_max(fl, FLT_MIN));
                break;
            }
            fl = fn;
        }
    }
    lev = pm_clamp(lev, 0.0f, (float)top);
    int l0 = (int)floor(lev);
    int l1 = min(l0 + 1, top);
    float t = lev - (float)l0;
    int n_0 = n0 >> l0, n_1 = n0 >> l1;
    moments a = load_moments(pyr, base + level_offsets[l0] + (py >> l0) * n_0 + (px >> l0));
    moments b = load_moments(pyr, base + level_offsets[l1] + (py >> l1) * n_1 + (px >> l1));
    /* the two levels lerped on level l0's scale (a sum over one level-l0 texel; b's over four of them
       counts 1/4), merged as a mixture: only ratios of m enter the VSGL. Per-texel averages
       (sum / 4^l) pushed a dim light's weights into subnormals and lost flux. */
    moments m = mix_moments(a, b, 1.0f - t, t / (float)(1 << (2 * (l1 - l0))));
    float wm = moment_weight(m, parts);
    write_vsgl(m, origins[face].xyz, wm > 0.0f ? total * inv_n / wm : 0.0f, parts, o);
}
