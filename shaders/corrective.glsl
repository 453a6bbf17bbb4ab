// The pose-space corrective, in rest space: d_v = sum_k a_k C[v, k]. CPU twin module: viewer.core.corrective.
//
// Compile-time constants (viewer.gpu.shader_plan): HAS_CORRECTIVE, HAS_NORMAL_COEFFICIENTS, COEFF_STRIDE, COEFF_VPT,
// ACTIVATION_GROUPS, WEIGHTED, KERNEL, POLYNOMIAL, EXAMPLE_COUNT, AXIS_COUNT, AXIS_VEC4S, CENTER_VEC4S, SIGMA_VEC4S.

#include "kernels.glsl"
#include "texels.glsl"

// sum_j a_j C_j over the 4 coefficients packed in 3 texels. CPU twin: viewer.core.corrective.blend_group.
vec3 blend_group(vec4 a, vec4 t0, vec4 t1, vec4 t2) {
    return a.x * t0.xyz + a.y * vec3(t0.w, t1.xy) + a.z * vec3(t1.zw, t2.x) + a.w * t2.yzw;
}

#if HAS_CORRECTIVE
#if WEIGHTED
// Weighted PSD: per vertex v and basis function k,
//   k < N:          psi(r_vk; sigma_k),  r_vk^2 = sum_a W[v, a] D[k, a],  D[k, a] = M[k, a] (u_a - c_ka)^2
//                                        (M: k's driver's axes; D is the same at every vertex: u_offsets)
//   k == N:         1                      (POLYNOMIAL >= 0)
//   N < k <= N + A: u_(k - N - 1)          (POLYNOMIAL == 1)
//   otherwise:      0                      (padding to a multiple of 4)
uniform vec4 u_pose[AXIS_VEC4S];        // normalised pose u, zero-padded (the polynomial basis)
uniform vec4 u_offsets[CENTER_VEC4S];   // D[k] at [k * AXIS_VEC4S, (k + 1) * AXIS_VEC4S), once per frame on the CPU
                                        // (viewer.core.corrective.pose_offsets)
uniform vec4 u_sigmas[SIGMA_VEC4S];     // sigma_k, 4 per vec4

// Basis function k at a vertex with these axis weights. CPU twin: viewer.core.corrective.weighted_activation.
float weighted_activation(vec4 axis_weights[AXIS_VEC4S], int k) {
    if (k < EXAMPLE_COUNT) {
        float r2 = 0.0;
        for (int g = 0; g < AXIS_VEC4S; ++g)
            r2 += dot(axis_weights[g], u_offsets[k * AXIS_VEC4S + g]);
        return kernel_value(KERNEL, sqrt(r2), u_sigmas[k / 4][k % 4]);
    }
    if (POLYNOMIAL >= 0 && k == EXAMPLE_COUNT) return 1.0;
    int a = k - EXAMPLE_COUNT - 1;
    if (POLYNOMIAL == 1 && a >= 0 && a < AXIS_COUNT) return u_pose[a / 4][a % 4];
    return 0.0;
}

// Basis functions 4 * group .. 4 * group + 3 at one vertex. CPU twin: viewer.core.corrective.weighted_activations.
vec4 weighted_activations(vec4 axis_weights[AXIS_VEC4S], int group) {
    int k = 4 * group;
    return vec4(weighted_activation(axis_weights, k), weighted_activation(axis_weights, k + 1),
                weighted_activation(axis_weights, k + 2), weighted_activation(axis_weights, k + 3));
}
#else
uniform vec4 u_activations[ACTIVATION_GROUPS];  // (C,) activations, zero-padded, 4 per vec4 (docs/performance.md)
uniform ivec4 u_active_groups[ACTIVE_VEC4S];    // the groups with a nonzero activation, ascending, 4 per ivec4
uniform int u_active_count;                     // how many (viewer.core.texels.active_groups)
#endif

// d_v = sum_k a_k C[slot, k] for the vertex's row `slot` (viewer.core.frame: a_slot when sparse, else the vertex);
// the normal deltas (when the mesh has them) are blended in the same loop with the same activations.
// CPU twin: viewer.core.corrective.pose_space_displacement.
void pose_space_displacement(int slot, out vec3 position_delta, out vec3 normal_delta) {
    position_delta = vec3(0.0);
    normal_delta = vec3(0.0);
    int chunk = slot / COEFF_VPT;
    int base = (slot - chunk * COEFF_VPT) * COEFF_STRIDE;
#if WEIGHTED
    vec4 axis_weights[AXIS_VEC4S];
    load_axis_weights(slot, axis_weights);
#endif
#if WEIGHTED
    for (int g = 0; g < ACTIVATION_GROUPS; ++g) {
        vec4 a = weighted_activations(axis_weights, g);
        if (a == vec4(0.0)) continue;  // a group no example reaches at this vertex costs no texel reads
#else
    // Only the active groups, in ascending order: a loop whose trip count is a uniform costs nothing for the inactive
    // ones even where the vertex stage runs both sides of a branch (llvmpipe's SIMD lanes); a pose at an example, the
    // other drivers at their defaults, blend shapes at zero read one group or none (docs/performance.md).
    for (int i = 0; i < u_active_count; ++i) {
        int g = u_active_groups[i / 4][i % 4];
        vec4 a = u_activations[g];
#endif
        int t = base + 3 * g;
        position_delta += blend_group(a, coefficient_texel(chunk, t), coefficient_texel(chunk, t + 1),
                                      coefficient_texel(chunk, t + 2));
#if HAS_NORMAL_COEFFICIENTS
        normal_delta += blend_group(a, normal_coefficient_texel(chunk, t), normal_coefficient_texel(chunk, t + 1),
                                    normal_coefficient_texel(chunk, t + 2));
#endif
    }
}
#endif  // HAS_CORRECTIVE
