#version 330
// Puts a texture (the 3-D view, drawn offscreen) on the window under the transparent viewport panel.
// CPU twin of main(): none needed, it draws a full-viewport quad.
in vec2 a_corner;  // (-1, -1) .. (1, 1)
out vec2 v_uv;

void main() {
    v_uv = 0.5 * a_corner + 0.5;
    gl_Position = vec4(a_corner, 0.0, 1.0);
}
