// Radial basis kernels psi(r; sigma). CPU twin module: viewer.core.kernels (same names, same argument order, same
// operation order). Kernel ids: viewer.core.kernels.KERNELS (Kernel.id).

float kernel_gaussian(float r, float sigma) { return exp(-(r * r) / (2.0 * sigma * sigma)); }

float kernel_linear(float r, float sigma) { return r; }

float kernel_cubic(float r, float sigma) { return r * r * r; }

// r^2 ln r, 0 at r = 0 (its limit).
float kernel_thin_plate(float r, float sigma) { return r > 0.0 ? r * r * log(r) : 0.0; }

float kernel_multiquadric(float r, float sigma) { return sqrt(r * r + sigma * sigma); }

float kernel_inverse_multiquadric(float r, float sigma) { return 1.0 / sqrt(r * r + sigma * sigma); }

// CPU twin: viewer.core.kernels.kernel_value (which dispatches by name). `kernel` is a compile-time constant in
// the mesh shaders, so the switch folds away.
float kernel_value(int kernel, float r, float sigma) {
    if (kernel == 0) return kernel_gaussian(r, sigma);
    if (kernel == 1) return kernel_linear(r, sigma);
    if (kernel == 2) return kernel_cubic(r, sigma);
    if (kernel == 3) return kernel_thin_plate(r, sigma);
    if (kernel == 4) return kernel_multiquadric(r, sigma);
    return kernel_inverse_multiquadric(r, sigma);
}
