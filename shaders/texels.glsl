// Texel addressing of per-vertex data. CPU twin module: viewer.core.texels (same names, same argument order).
//
// Per-row texture layout (planned by viewer.core.texels.plan_vertex_layout): row s's block of STRIDE RGBA texels
// (32- or 16-bit floats) starts at texel (s % VPT) * STRIDE of texture s / VPT; texels run along rows of WIDTH
// (wrapping at the size limit). A row is a vertex's (all of them when dense, the moving ones when sparse).
// Coefficients: the C * 3 floats of a row (C padded to a multiple of 4 with zeros) contiguously, so 4 coefficients
// = 12 floats = 3 texels, blended with one vec4 of activations.
//
// Compile-time constants (viewer.gpu.shader_plan, 0 when a feature is absent): HAS_CORRECTIVE,
// HAS_NORMAL_COEFFICIENTS, COEFF_TEXTURES, COEFF_WIDTH, WEIGHTED, AXIS_VEC4S, AXIS_WIDTH.

// CPU twin: viewer.core.texels.wrap_texel.
ivec2 wrap_texel(int texel, int width) { return ivec2(texel % width, texel / width); }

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

// Texel `texel` of coefficient texture `chunk`. CPU twin: viewer.core.texels.coefficient_texel.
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

// The same addressing in the normal-coefficient textures. CPU twin: viewer.core.texels.normal_coefficient_texel.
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
uniform sampler2D u_axis_weights;  // AXIS_VEC4S texels per row, wrapped at AXIS_WIDTH

// A row's weight on each pose-space axis (weighted PSD). CPU twin: viewer.core.texels.load_axis_weights.
void load_axis_weights(int slot, out vec4 axis_weights[AXIS_VEC4S]) {
    for (int g = 0; g < AXIS_VEC4S; ++g)
        axis_weights[g] = texelFetch(u_axis_weights, wrap_texel(slot * AXIS_VEC4S + g, AXIS_WIDTH), 0);
}
#endif  // WEIGHTED
#endif  // HAS_CORRECTIVE
