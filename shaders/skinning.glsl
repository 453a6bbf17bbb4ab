// Linear blend skinning and the rigid transform of an unskinned node. CPU twin module: viewer.core.skinning.
//
// Compile-time constants (viewer.gpu.shader_plan): HAS_SKIN, SKIN_SETS.

#include "texels.glsl"

// Unit vector, or zero for a zero vector. CPU twin: viewer.core.skinning.safe_normalize.
vec3 safe_normalize(vec3 v) {
    float len = length(v);
    return len > 0.0 ? v / len : vec3(0.0);
}

#if HAS_SKIN
uniform sampler2D u_bones;   // 4 RGBA32F texels per matrix, one per column (CONVENTIONS.md), wrapped at u_bone_width
uniform int u_bone_width;

// Bone matrix `joint` from its four column texels. CPU twin: viewer.core.skinning.bone_matrix.
mat4 bone_matrix(int joint) {
    int t = 4 * joint;
    return mat4(texelFetch(u_bones, wrap_texel(t, u_bone_width), 0), texelFetch(u_bones, wrap_texel(t + 1, u_bone_width), 0),
                texelFetch(u_bones, wrap_texel(t + 2, u_bone_width), 0), texelFetch(u_bones, wrap_texel(t + 3, u_bone_width), 0));
}

// sum_i w_i S_(j_i) over all influence sets, once per vertex. CPU twin: viewer.core.skinning.blend_skin_matrix.
mat4 blend_skin_matrix(uvec4 joints[SKIN_SETS], vec4 weights[SKIN_SETS]) {
    mat4 m = mat4(0.0);
    for (int s = 0; s < SKIN_SETS; ++s)
        for (int i = 0; i < 4; ++i)
            if (weights[s][i] != 0.0) m += weights[s][i] * bone_matrix(int(joints[s][i]));
    return m;
}

// A point by the blended matrix. CPU twin: viewer.core.skinning.skin_positions.
vec3 skin_positions(vec3 position, mat4 skin) { return (skin * vec4(position, 1.0)).xyz; }

// A normal by the blended matrix's upper 3x3, as three.js does (exact for rigid and uniformly scaled bones).
// CPU twin: viewer.core.skinning.skin_normals.
vec3 skin_normals(vec3 normal, mat4 skin) { return safe_normalize(mat3(skin) * normal); }
#endif  // HAS_SKIN

// A point by an unskinned mesh node's world matrix. CPU twin: viewer.core.skinning.transform_points.
vec3 transform_points(mat4 model, vec3 position) { return (model * vec4(position, 1.0)).xyz; }

// A normal by the normal matrix (inverse transpose of the model's upper 3x3, computed once per frame on the CPU:
// viewer.core.skinning.normal_matrix). CPU twin: viewer.core.skinning.transform_normals.
vec3 transform_normals(mat3 normal_matrix, vec3 normal) { return safe_normalize(normal_matrix * normal); }
