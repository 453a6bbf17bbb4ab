#version 330
// The deforming vertex program, composed of chunks in the order of operations (CONVENTIONS.md):
//   rest --> + pose_space_displacement (corrective.glsl, rest space) --> skinning (skinning.glsl) --> projection
// CPU twin of main(): viewer.core.deform.deform_cpu.
// The same program, without a fragment stage, is the transform-feedback readback (varyings Vertex.world_*).
#include "corrective.glsl"
#include "skinning.glsl"

in vec3 a_position;  // rest position (V, 3)
in vec3 a_normal;    // rest normal (V, 3)
#if SPARSE
in int a_slot;       // the vertex's row of corrective data, -1 for none (viewer.core.frame.StaticInputs.slots)
#endif
#if HAS_VERTEX_COLOR
in vec4 a_color;
#endif
#if HAS_TEXTURE
in vec2 a_uv;        // base-colour texture coordinates (viewer.core.frame.StaticInputs.uv)
#endif
#if HAS_SKIN
in uvec4 a_joints0;
in vec4 a_weights0;
#if SKIN_SETS > 1
in uvec4 a_joints1;
in vec4 a_weights1;
#endif
#if SKIN_SETS > 2
in uvec4 a_joints2;
in vec4 a_weights2;
#endif
#if SKIN_SETS > 3
in uvec4 a_joints3;
in vec4 a_weights3;
#endif
#else
uniform mat4 u_model;
uniform mat3 u_normal_matrix;  // viewer.core.skinning.normal_matrix(u_model), once per frame
#endif

uniform mat4 u_view_projection;
uniform vec4 u_base_color;

out Vertex {
    vec3 world_position;
    vec3 world_normal;
    float displacement;  // |pose-space corrective| in rest space (heat map)
    vec4 color;
    vec2 uv;
} vs_out;

void main() {
    vec3 position = a_position;
    vec3 normal = a_normal;
    float displacement = 0.0;
#if HAS_CORRECTIVE
#if SPARSE
    int slot = a_slot;
#else
    int slot = gl_VertexID;
#endif
    if (slot >= 0) {
        vec3 position_delta;
        vec3 normal_delta;
        pose_space_displacement(slot, position_delta, normal_delta);
        position += position_delta;
        normal += normal_delta;  // zero without normal coefficients: the rest normal is kept
        displacement = length(position_delta);
    }
#endif
#if HAS_SKIN
    uvec4 joints[SKIN_SETS];
    vec4 weights[SKIN_SETS];
    joints[0] = a_joints0;
    weights[0] = a_weights0;
#if SKIN_SETS > 1
    joints[1] = a_joints1;
    weights[1] = a_weights1;
#endif
#if SKIN_SETS > 2
    joints[2] = a_joints2;
    weights[2] = a_weights2;
#endif
#if SKIN_SETS > 3
    joints[3] = a_joints3;
    weights[3] = a_weights3;
#endif
    mat4 skin = blend_skin_matrix(joints, weights);
    vs_out.world_position = skin_positions(position, skin);
    vs_out.world_normal = skin_normals(normal, skin);
#else
    vs_out.world_position = transform_points(u_model, position);
    vs_out.world_normal = transform_normals(u_normal_matrix, normal);
#endif
    vs_out.displacement = displacement;
#if HAS_VERTEX_COLOR
    vs_out.color = a_color;
#else
    vs_out.color = u_base_color;
#endif
#if HAS_TEXTURE
    vs_out.uv = a_uv;
#else
    vs_out.uv = vec2(0.0);
#endif
    gl_Position = u_view_projection * vec4(vs_out.world_position, 1.0);
}
