// Shading shared by the mesh fragment stage. Colours are given in sRGB and lit in linear light.
// CPU twin module: viewer.core.shading.
// Same names, same order of operations; tests/test_gpu_shading.py compares
// rendered pixels with them.

vec3 srgb_to_linear(vec3 c) { return pow(max(c, vec3(0.0)), vec3(2.2)); }

vec3 linear_to_srgb(vec3 c) { return pow(clamp(c, 0.0, 1.0), vec3(1.0 / 2.2)); }

// Soft shoulder instead of a hard clip on highlights. CPU twin: viewer.core.shading.tone_map.
vec3 tone_map(vec3 color) { return color / (1.0 + 0.25 * color); }

// Coverage of a wireframe line at a fragment `edge_distance` pixels (per edge) from the triangle's edges, lines
// `width` pixels from the edge at half coverage. CPU twin: viewer.core.shading.wire_coverage.
float wire_coverage(vec3 edge_distance, float width) {
    float edge = min(min(edge_distance.x, edge_distance.y), edge_distance.z);
    return 1.0 - smoothstep(width - 0.5, width + 0.5, edge);
}

// Displacement heat map: dark blue (0) -> blue -> teal -> yellow -> red (1), piecewise linear in sRGB.
vec3 heat_ramp(float t) {
    const vec3 c0 = vec3(0.05, 0.05, 0.35);
    const vec3 c1 = vec3(0.00, 0.45, 0.90);
    const vec3 c2 = vec3(0.10, 0.80, 0.60);
    const vec3 c3 = vec3(0.95, 0.85, 0.10);
    const vec3 c4 = vec3(0.85, 0.10, 0.05);
    float x = clamp(t, 0.0, 1.0) * 4.0;
    if (x < 1.0) return mix(c0, c1, x);
    if (x < 2.0) return mix(c1, c2, x - 1.0);
    if (x < 3.0) return mix(c2, c3, x - 2.0);
    return mix(c3, c4, x - 3.0);
}

// One directional light: wrapped Lambert diffuse plus a normalised Blinn-Phong highlight.
vec3 directional(vec3 n, vec3 v, vec3 l, vec3 radiance, vec3 albedo, float shininess, float specular) {
    float ndl = dot(n, l);
    float diffuse = max((ndl + 0.15) / 1.15, 0.0);  // slight wrap softens the terminator
    vec3 h = normalize(l + v);
    float spec = ndl > 0.0 ? specular * (shininess + 8.0) / 25.13 * pow(max(dot(n, h), 0.0), shininess) : 0.0;
    return radiance * (albedo * diffuse + vec3(spec) * max(ndl, 0.0));
}

// Key + fill + rim lights (directions in world space, towards the light, fixed relative to the camera by the
// renderer) over a sky/ground hemisphere ambient.
vec3 studio_lighting(vec3 n, vec3 v, vec3 albedo, vec3 key_dir, vec3 fill_dir, vec3 rim_dir) {
    vec3 sky = vec3(0.11, 0.12, 0.15);
    vec3 ground = vec3(0.035, 0.03, 0.025);
    vec3 color = albedo * mix(ground, sky, 0.5 + 0.5 * n.y);
    color += directional(n, v, key_dir, vec3(1.45, 1.36, 1.24), albedo, 48.0, 0.25);
    color += directional(n, v, fill_dir, vec3(0.26, 0.30, 0.40), albedo, 16.0, 0.05);
    float rim = pow(1.0 - max(dot(n, v), 0.0), 3.0) * max(dot(n, rim_dir) + 0.3, 0.0);
    color += vec3(0.30, 0.33, 0.40) * rim;
    return color;
}

// A single light at the eye over a flat ambient: the plainest look, for inspecting shape.
vec3 headlight_lighting(vec3 n, vec3 v, vec3 albedo) {
    return albedo * 0.15 + directional(n, v, v, vec3(1.15), albedo, 32.0, 0.15);
}
