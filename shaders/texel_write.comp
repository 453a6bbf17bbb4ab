#version 430
// Writes scattered texels of a per-vertex data texture (the live link's replaced morph target: its one or two
// texels in each changed vertex's block, viewer.core.texels.target_texels), instead of the rows that hold them.
// CPU twin of main(): viewer.gpu.textures._patch_texture (the same texels set in numpy, in bands of rows read back,
// where there is no GL 4.3). The texel addressing is viewer.core.texels.VertexTextureLayout.texel_location's. The
// values are stored as given: for an RGBA16F texture they are float16 values already, so the conversion is exact.
// Defines: TEXEL_FORMAT (rgba32f or rgba16f, the texture's).
layout(local_size_x = 64) in;
layout(TEXEL_FORMAT, binding = 0) uniform writeonly image2D u_target;

struct Texel {
    ivec4 where;  // (x, y, unused, unused): std430 puts the vec4 after 16 bytes
    vec4 value;
};
layout(std430, binding = 0) readonly buffer Texels { Texel texels[]; };
uniform int u_count;

void main() {
    int i = int(gl_GlobalInvocationID.x);
    if (i >= u_count) {
        return;
    }
    imageStore(u_target, texels[i].where.xy, texels[i].value);
}
