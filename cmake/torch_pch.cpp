// The translation unit of ragruss_torch_pch, the target that owns the shared torch precompiled header
// (cmake/RagrussModule.cmake, ragruss_torch_pch); it defines nothing.
