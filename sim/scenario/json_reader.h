#pragma once
// Validated reading of a JSON document: every error names the file and the JSON
// path ("scenes/x.json: $.objects[2].radius_m: expected a number, got \"big\""),
// and keys nobody asked for are errors, so a typo never passes silently.

#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace avm::sim {

class ScenarioError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class JsonReader {
 public:
  JsonReader(const nlohmann::json* node, std::string file, std::string path);

  // Reads and parses a whole file; throws ScenarioError on I/O or syntax errors.
  static nlohmann::json ParseFile(const std::string& file);

  const std::string& file() const { return file_; }
  const std::string& path() const { return path_; }
  const nlohmann::json& node() const { return *node_; }

  // This node must be an object / array; throws otherwise.
  void RequireObject() const;
  bool Has(const std::string& key) const;

  // Child readers. Required: throws when missing. Optional: nullopt when missing.
  JsonReader Child(const std::string& key) const;
  std::optional<JsonReader> OptionalChild(const std::string& key) const;
  std::vector<JsonReader> Elements() const;  // this node must be an array

  double Number(const std::string& key) const;
  double Number(const std::string& key, double fallback) const;
  int Int(const std::string& key) const;
  int Int(const std::string& key, int fallback) const;
  bool Bool(const std::string& key, bool fallback) const;
  std::string String(const std::string& key) const;
  std::string String(const std::string& key, const std::string& fallback) const;
  // A fixed-length array of numbers.
  std::vector<double> Numbers(const std::string& key, size_t count) const;

  // Value of this node itself.
  double AsNumber() const;
  std::string AsString() const;

  // Throws naming every key of this object that no accessor consumed.
  void RejectUnknownKeys() const;
  [[noreturn]] void Fail(const std::string& message) const;
  [[noreturn]] void FailKey(const std::string& key, const std::string& message) const;

 private:
  void Use(const std::string& key) const { used_->insert(key); }
  std::string KeyPath(const std::string& key) const { return path_ + "." + key; }

  const nlohmann::json* node_;
  std::string file_;
  std::string path_;
  std::shared_ptr<std::set<std::string>> used_;
};

// "a number", "a string", ... for messages.
std::string JsonTypeName(const nlohmann::json& value);

}  // namespace avm::sim
