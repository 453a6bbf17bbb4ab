#version 330
// Single-pass wireframe: each fragment gets its window-space distance to the triangle's three edges
// (noperspective), and mesh.frag darkens the fragments within a pixel or so of an edge.
// CPU twin module: viewer.core.wireframe. CPU twin of main(): viewer.core.wireframe.edge_heights.
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;

uniform vec2 u_viewport_size;

in Vertex {
    vec3 world_position;
    vec3 world_normal;
    float displacement;
    vec4 color;
    vec2 uv;
} gs_in[];

out Vertex {
    vec3 world_position;
    vec3 world_normal;
    float displacement;
    vec4 color;
    vec2 uv;
} gs_out;

noperspective out vec3 g_edge_distance;

// Window-space position of a clip-space vertex (pixels). CPU twin: viewer.core.wireframe.to_window.
vec2 to_window(vec4 clip) { return 0.5 * (clip.xy / clip.w + 1.0) * u_viewport_size; }

void main() {
    vec2 p0 = to_window(gl_in[0].gl_Position);
    vec2 p1 = to_window(gl_in[1].gl_Position);
    vec2 p2 = to_window(gl_in[2].gl_Position);
    float area = abs((p1.x - p0.x) * (p2.y - p0.y) - (p2.x - p0.x) * (p1.y - p0.y));  // twice the area
    // Height of each vertex over its opposite edge.
    vec3 heights = area / max(vec3(length(p2 - p1), length(p2 - p0), length(p1 - p0)), vec3(1e-6));
    for (int i = 0; i < 3; ++i) {
        gs_out.world_position = gs_in[i].world_position;
        gs_out.world_normal = gs_in[i].world_normal;
        gs_out.displacement = gs_in[i].displacement;
        gs_out.color = gs_in[i].color;
        gs_out.uv = gs_in[i].uv;
        g_edge_distance = vec3(0.0);
        g_edge_distance[i] = heights[i];
        gl_Position = gl_in[i].gl_Position;
        EmitVertex();
    }
    EndPrimitive();
}
