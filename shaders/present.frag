#version 330
// The 3-D view's texture, copied (filtered when it was drawn at a lower resolution), without blending.
// CPU twin of main(): none needed, it samples the texture.
uniform sampler2D u_image;
in vec2 v_uv;
out vec4 f_color;

void main() { f_color = vec4(texture(u_image, v_uv).rgb, 1.0); }
