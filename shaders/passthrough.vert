#version 330
// Already-deformed geometry (e.g. from viewer.core.deform.deform_cpu) into the same fragment stage as mesh.vert:
// the image tests compare the two, and a CPU-deformed frame can be drawn with the same look.
// CPU twin of main(): none needed, it passes deform_cpu's outputs through unchanged.
in vec3 a_position;       // world position (V, 3)
in vec3 a_normal;         // world normal (V, 3)
in float a_displacement;  // |corrective| in rest space
#if HAS_VERTEX_COLOR
in vec4 a_color;
#endif
#if HAS_TEXTURE
in vec2 a_uv;             // base-colour texture coordinates
#endif

uniform mat4 u_view_projection;
uniform vec4 u_base_color;

out Vertex {
    vec3 world_position;
    vec3 world_normal;
    float displacement;
    vec4 color;
    vec2 uv;
} vs_out;

void main() {
    vs_out.world_position = a_position;
    vs_out.world_normal = a_normal;
    vs_out.displacement = a_displacement;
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
    gl_Position = u_view_projection * vec4(a_position, 1.0);
}
