#version 330
// Shading of the deformed mesh (after mesh.vert or passthrough.vert, optionally wireframe.geom).
// Two-sided: back faces are lit with the flipped normal.
// CPU twin module: viewer.core.shading. CPU twin of main(): viewer.core.shading.shade.
#include "shading.glsl"

in Vertex {
    vec3 world_position;
    vec3 world_normal;
    float displacement;
    vec4 color;
    vec2 uv;
} fs_in;

#if WIREFRAME
noperspective in vec3 g_edge_distance;
uniform vec4 u_wire_color;
uniform float u_wire_width;  // pixels
#endif

#if HAS_TEXTURE
uniform sampler2D u_base_texture;  // sRGB-encoded base colour (viewer.core.model.Texture), its glTF sampler
uniform bool u_textured;           // this draw range's material has a texture (MeshRenderer draws per texture)
#endif

uniform vec3 u_eye;
uniform int u_lighting;      // 0 studio, 1 headlight, 2 normals (viewer.gpu.renderer.LIGHTING_IDS)
uniform bool u_heatmap;
uniform float u_heatmap_scale;  // displacement (rest-space length units) that maps to the top of the ramp
uniform vec3 u_key_dir;
uniform vec3 u_fill_dir;
uniform vec3 u_rim_dir;

out vec4 f_color;

void main() {
    vec3 p = fs_in.world_position;
    vec3 n = fs_in.world_normal;
    float len = length(n);
    // A vertex without a normal (zero) falls back to the facet normal.
    n = len > 1e-8 ? n / len : normalize(cross(dFdx(p), dFdy(p)));
    if (!gl_FrontFacing) n = -n;
    vec3 v = normalize(u_eye - p);
    vec3 srgb = u_heatmap ? heat_ramp(fs_in.displacement / u_heatmap_scale) : fs_in.color.rgb;
    vec3 albedo = srgb_to_linear(srgb);
    float alpha = fs_in.color.a;
#if HAS_TEXTURE
    if (u_textured && !u_heatmap) {
        vec4 texel = texture(u_base_texture, fs_in.uv);
        albedo *= srgb_to_linear(texel.rgb);
        alpha *= texel.a;
    }
#endif
    vec3 color;
    if (u_lighting == 2) {
        color = srgb_to_linear(0.5 + 0.5 * n);
    } else if (u_lighting == 1) {
        color = headlight_lighting(n, v, albedo);
    } else {
        color = studio_lighting(n, v, albedo, u_key_dir, u_fill_dir, u_rim_dir);
    }
    color = tone_map(color);
#if WIREFRAME
    color = mix(color, srgb_to_linear(u_wire_color.rgb), wire_coverage(g_edge_distance, u_wire_width) * u_wire_color.a);
#endif
    f_color = vec4(linear_to_srgb(color), alpha);
}
