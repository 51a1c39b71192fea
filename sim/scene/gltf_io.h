#pragma once
// glTF 2.0 assets through tinygltf: loading into a Model, and writing the
// project's own generated assets.

#include <string>

#include "sim/scene/mesh.h"

namespace avm::sim {

// Loads every triangle primitive of the default scene (node transforms applied),
// with base-colour factors and textures. Throws std::runtime_error naming the
// file and the problem (missing file, unsupported primitive mode or accessor type).
Model LoadGltfModel(const std::string& path);

// Writes `model` as a self-contained .gltf (buffers and images embedded).
void SaveGltfModel(const Model& model, const std::string& path);

}  // namespace avm::sim
