// Per-vertex deformation: the GLSL twins of viewer/core/deform.py (same names, same order of operations).
//
//   rest --> rest + pose_space_displacement --> skin (linear blend skinning) --> projection
//
// Compile-time constants (all defined by viewer/gpu/renderer.py, 0 when a feature is absent):
//   HAS_CORRECTIVE, HAS_NORMAL_COEFFICIENTS, COEFF_TEXTURES, COEFF_STRIDE, COEFF_WIDTH, COEFF_VPT,
//   ACTIVATION_GROUPS, WEIGHTED, KERNEL, POLYNOMIAL, EXAMPLE_COUNT, AXIS_COUNT, AXIS_VEC4S, CENTER_VEC4S,
//   AXIS_WIDTH, HAS_SKIN, SKIN_SETS.
//
// Per-vertex texture layout (viewer/gpu/textures.py): vertex v's block of STRIDE RGBA32F texels starts at texel
// (v % VPT) * STRIDE of texture v / VPT; texels run along rows of WIDTH (wrapping at the size limit).
// Coefficients: the C * 3 floats of a vertex (C padded to a multiple of 4 with zeros) contiguously, so 4
// coefficients = 12 floats = 3 texels, blended with one vec4 of activations.

#include "kernels.glsl"

// CPU twin: viewer.gpu.textures.wrap_texel.
ivec2 wrap_texel(int texel, int width) { return ivec2(texel % width, texel / width); }

// CPU twin: viewer.core.deform.normalize_rows.
vec3 safe_normalize(vec3 v) {
    float len = length(v);
    return len > 0.0 ? v / len : vec3(0.0);
}

#if HAS_CORRECTIVE
uniform sampler2D u_coefficients0;
#if COEFF_TEXTURES > 1
uniform sampler2D u_coefficients1;
#endif
#if COEFF_TEXTURES > 2
uniform sampler2D u_coefficients2;
#endif
#if COEFF_TEXTURES > 3
uniform sampler2D u_coefficients3;
#endif

vec4 coefficient_texel(int chunk, int texel) {
    ivec2 p = wrap_texel(texel, COEFF_WIDTH);
#if COEFF_TEXTURES > 3
    if (chunk == 3) return texelFetch(u_coefficients3, p, 0);
#endif
#if COEFF_TEXTURES > 2
    if (chunk == 2) return texelFetch(u_coefficients2, p, 0);
#endif
#if COEFF_TEXTURES > 1
    if (chunk == 1) return texelFetch(u_coefficients1, p, 0);
#endif
    return texelFetch(u_coefficients0, p, 0);
}

#if HAS_NORMAL_COEFFICIENTS
uniform sampler2D u_normal_coefficients0;
#if COEFF_TEXTURES > 1
uniform sampler2D u_normal_coefficients1;
#endif
#if COEFF_TEXTURES > 2
uniform sampler2D u_normal_coefficients2;
#endif
#if COEFF_TEXTURES > 3
uniform sampler2D u_normal_coefficients3;
#endif

vec4 normal_coefficient_texel(int chunk, int texel) {
    ivec2 p = wrap_texel(texel, COEFF_WIDTH);
#if COEFF_TEXTURES > 3
    if (chunk == 3) return texelFetch(u_normal_coefficients3, p, 0);
#endif
#if COEFF_TEXTURES > 2
    if (chunk == 2) return texelFetch(u_normal_coefficients2, p, 0);
#endif
#if COEFF_TEXTURES > 1
    if (chunk == 1) return texelFetch(u_normal_coefficients1, p, 0);
#endif
    return texelFetch(u_normal_coefficients0, p, 0);
}
#endif  // HAS_NORMAL_COEFFICIENTS

#if WEIGHTED
// Weighted PSD (CPU twin: viewer.core.wpsd.weighted_activations): per vertex v and basis function k,
//   k < N:          psi(r_vk),  r_vk^2 = sum_a W[v, a] (u_a - c_ka)^2
//   k == N:         1                      (POLYNOMIAL >= 0)
//   N < k <= N + A: u_(k - N - 1)          (POLYNOMIAL == 1)
//   otherwise:      0                      (padding to a multiple of 4)
uniform vec4 u_pose[AXIS_VEC4S];        // normalised pose u, zero-padded
uniform vec4 u_centers[CENTER_VEC4S];   // example k's centre at [k * AXIS_VEC4S, (k + 1) * AXIS_VEC4S)
uniform float u_sigma;
uniform sampler2D u_axis_weights;       // AXIS_VEC4S texels per vertex, wrapped at AXIS_WIDTH

void load_axis_weights(int vertex, out vec4 axis_weights[AXIS_VEC4S]) {
    for (int g = 0; g < AXIS_VEC4S; ++g)
        axis_weights[g] = texelFetch(u_axis_weights, wrap_texel(vertex * AXIS_VEC4S + g, AXIS_WIDTH), 0);
}

float weighted_activation(vec4 axis_weights[AXIS_VEC4S], int k) {
    if (k < EXAMPLE_COUNT) {
        float r2 = 0.0;
        for (int g = 0; g < AXIS_VEC4S; ++g) {
            vec4 d = u_pose[g] - u_centers[k * AXIS_VEC4S + g];
            r2 += dot(axis_weights[g], d * d);
        }
        return kernel_value(KERNEL, sqrt(r2), u_sigma);
    }
    if (POLYNOMIAL >= 0 && k == EXAMPLE_COUNT) return 1.0;
    int a = k - EXAMPLE_COUNT - 1;
    if (POLYNOMIAL == 1 && a >= 0 && a < AXIS_COUNT) return u_pose[a / 4][a % 4];
    return 0.0;
}

// Activations of basis functions 4 * group .. 4 * group + 3 at one vertex.
vec4 weighted_activations(vec4 axis_weights[AXIS_VEC4S], int group) {
    int k = 4 * group;
    return vec4(weighted_activation(axis_weights, k), weighted_activation(axis_weights, k + 1),
                weighted_activation(axis_weights, k + 2), weighted_activation(axis_weights, k + 3));
}
#else
uniform vec4 u_activations[ACTIVATION_GROUPS];  // (C,) activations, zero-padded, 4 per vec4 (PERFORMANCE.md trap 4)
#endif

// sum_j a_j C_j over the 4 coefficients packed in 3 texels.
vec3 blend_group(vec4 a, vec4 t0, vec4 t1, vec4 t2) {
    return a.x * t0.xyz + a.y * vec3(t0.w, t1.xy) + a.z * vec3(t1.zw, t2.x) + a.w * t2.yzw;
}

// CPU twin: viewer.core.deform.pose_space_displacement, d_v = sum_k a_k C[v, k]; the normal deltas (when the
// mesh has them) are blended in the same loop with the same activations.
void pose_space_displacement(int vertex, out vec3 position_delta, out vec3 normal_delta) {
    position_delta = vec3(0.0);
    normal_delta = vec3(0.0);
    int chunk = vertex / COEFF_VPT;
    int base = (vertex - chunk * COEFF_VPT) * COEFF_STRIDE;
#if WEIGHTED
    vec4 axis_weights[AXIS_VEC4S];
    load_axis_weights(vertex, axis_weights);
#endif
    for (int g = 0; g < ACTIVATION_GROUPS; ++g) {
#if WEIGHTED
        vec4 a = weighted_activations(axis_weights, g);
#else
        vec4 a = u_activations[g];
#endif
        if (a == vec4(0.0)) continue;  // inactive examples cost no texel reads (Shepard, blend shapes)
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

#if HAS_SKIN
uniform sampler2D u_bones;   // 4 RGBA32F texels per matrix, one per column (CONVENTIONS.md), wrapped at u_bone_width
uniform int u_bone_width;

// CPU twin: viewer.core.deform.bone_matrices_from_texture.
mat4 bone_matrix(int joint) {
    int t = 4 * joint;
    return mat4(texelFetch(u_bones, wrap_texel(t, u_bone_width), 0), texelFetch(u_bones, wrap_texel(t + 1, u_bone_width), 0),
                texelFetch(u_bones, wrap_texel(t + 2, u_bone_width), 0), texelFetch(u_bones, wrap_texel(t + 3, u_bone_width), 0));
}

// CPU twin: viewer.core.deform.blend_skin_matrix, sum_i w_i S_(j_i) over all influence sets.
mat4 blend_skin_matrix(uvec4 joints[SKIN_SETS], vec4 weights[SKIN_SETS]) {
    mat4 m = mat4(0.0);
    for (int s = 0; s < SKIN_SETS; ++s)
        for (int i = 0; i < 4; ++i)
            if (weights[s][i] != 0.0) m += weights[s][i] * bone_matrix(int(joints[s][i]));
    return m;
}

// CPU twins: viewer.core.deform.skin_positions / skin_normals. The numpy twins blend the matrix themselves; here
// it is blended once per vertex (blend_skin_matrix) and passed in, so positions and normals share the fetches.
vec3 skin_positions(vec3 position, mat4 skin) { return (skin * vec4(position, 1.0)).xyz; }

vec3 skin_normals(vec3 normal, mat4 skin) { return safe_normalize(mat3(skin) * normal); }
#endif  // HAS_SKIN

// CPU twins: viewer.core.deform.transform_points / transform_normals (an unskinned mesh node's world matrix).
vec3 transform_points(mat4 matrix, vec3 position) { return (matrix * vec4(position, 1.0)).xyz; }

vec3 transform_normals(mat4 matrix, vec3 normal) { return safe_normalize(transpose(inverse(mat3(matrix))) * normal); }
