#include "sim/scenario/json_reader.h"

#include <cmath>
#include <fstream>
#include <sstream>

namespace avm::sim {

std::string JsonTypeName(const nlohmann::json& v) {
  switch (v.type()) {
    case nlohmann::json::value_t::null: return "null";
    case nlohmann::json::value_t::boolean: return "a boolean";
    case nlohmann::json::value_t::number_integer:
    case nlohmann::json::value_t::number_unsigned:
    case nlohmann::json::value_t::number_float: return "a number";
    case nlohmann::json::value_t::string: return "a string";
    case nlohmann::json::value_t::array: return "an array";
    case nlohmann::json::value_t::object: return "an object";
    default: return "an unsupported value";
  }
}

namespace {

std::string Shown(const nlohmann::json& v) {
  std::string text = v.dump();
  if (text.size() > 60) text = text.substr(0, 57) + "...";
  return text;
}

}  // namespace

JsonReader::JsonReader(const nlohmann::json* node, std::string file, std::string path)
    : node_(node), file_(std::move(file)), path_(std::move(path)),
      used_(std::make_shared<std::set<std::string>>()) {}

nlohmann::json JsonReader::ParseFile(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw ScenarioError(file + ": cannot open file");
  std::stringstream text;
  text << in.rdbuf();
  try {
    return nlohmann::json::parse(text.str());
  } catch (const nlohmann::json::parse_error& e) {
    throw ScenarioError(file + ": not valid JSON: " + e.what());
  }
}

void JsonReader::Fail(const std::string& message) const {
  throw ScenarioError(file_ + ": " + path_ + ": " + message);
}

void JsonReader::FailKey(const std::string& key, const std::string& message) const {
  throw ScenarioError(file_ + ": " + KeyPath(key) + ": " + message);
}

void JsonReader::RequireObject() const {
  if (!node_->is_object()) Fail("expected an object, got " + JsonTypeName(*node_));
}

bool JsonReader::Has(const std::string& key) const {
  return node_->is_object() && node_->contains(key);
}

JsonReader JsonReader::Child(const std::string& key) const {
  RequireObject();
  Use(key);
  if (!node_->contains(key)) FailKey(key, "missing required key");
  return JsonReader(&(*node_)[key], file_, KeyPath(key));
}

std::optional<JsonReader> JsonReader::OptionalChild(const std::string& key) const {
  RequireObject();
  Use(key);
  if (!node_->contains(key)) return std::nullopt;
  return JsonReader(&(*node_)[key], file_, KeyPath(key));
}

std::vector<JsonReader> JsonReader::Elements() const {
  if (!node_->is_array()) Fail("expected an array, got " + JsonTypeName(*node_));
  std::vector<JsonReader> out;
  for (size_t i = 0; i < node_->size(); ++i) {
    out.emplace_back(&(*node_)[i], file_, path_ + "[" + std::to_string(i) + "]");
  }
  return out;
}

double JsonReader::AsNumber() const {
  if (!node_->is_number()) Fail("expected a number, got " + JsonTypeName(*node_) + " " + Shown(*node_));
  const double v = node_->get<double>();
  if (!std::isfinite(v)) Fail("number is not finite");
  return v;
}

std::string JsonReader::AsString() const {
  if (!node_->is_string()) Fail("expected a string, got " + JsonTypeName(*node_) + " " + Shown(*node_));
  return node_->get<std::string>();
}

double JsonReader::Number(const std::string& key) const { return Child(key).AsNumber(); }

double JsonReader::Number(const std::string& key, double fallback) const {
  const auto child = OptionalChild(key);
  return child ? child->AsNumber() : fallback;
}

int JsonReader::Int(const std::string& key) const {
  const JsonReader child = Child(key);
  const double v = child.AsNumber();
  if (v != std::floor(v) || std::abs(v) > 2e9) child.Fail("expected an integer, got " + Shown(child.node()));
  return static_cast<int>(v);
}

int JsonReader::Int(const std::string& key, int fallback) const {
  return Has(key) ? Int(key) : (Use(key), fallback);
}

bool JsonReader::Bool(const std::string& key, bool fallback) const {
  const auto child = OptionalChild(key);
  if (!child) return fallback;
  if (!child->node().is_boolean()) {
    child->Fail("expected a boolean, got " + JsonTypeName(child->node()) + " " + Shown(child->node()));
  }
  return child->node().get<bool>();
}

std::string JsonReader::String(const std::string& key) const { return Child(key).AsString(); }

std::string JsonReader::String(const std::string& key, const std::string& fallback) const {
  const auto child = OptionalChild(key);
  return child ? child->AsString() : fallback;
}

std::vector<double> JsonReader::Numbers(const std::string& key, size_t count) const {
  const JsonReader child = Child(key);
  const std::vector<JsonReader> elements = child.Elements();
  if (elements.size() != count) {
    child.Fail("expected an array of " + std::to_string(count) + " numbers, got " +
               std::to_string(elements.size()) + " elements");
  }
  std::vector<double> out;
  for (const JsonReader& e : elements) out.push_back(e.AsNumber());
  return out;
}

void JsonReader::RejectUnknownKeys() const {
  RequireObject();
  for (const auto& item : node_->items()) {
    if (!used_->count(item.key())) FailKey(item.key(), "unknown key");
  }
}

}  // namespace avm::sim
