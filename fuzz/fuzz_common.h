#pragma once
// Shared by the fuzz targets: the input written to a file of this process's own
// (the loaders take paths, as the CLI does).
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

namespace avm::fuzz {

inline std::filesystem::path Scratch() {
  static const std::filesystem::path dir = [] {
    const auto d = std::filesystem::temp_directory_path() / ("avm_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

inline std::string WriteInput(const std::string& name, const uint8_t* data, size_t size) {
  const std::filesystem::path path = Scratch() / name;
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path.string();
}

}  // namespace avm::fuzz
