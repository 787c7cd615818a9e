#include "ragruss/llm/lora.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"

namespace ragruss::llm {

namespace {

const std::string kPeftPrefix = "base_model.model.";  // PEFT's wrapper path in saved keys

std::string last_component(const std::string& name) {
  const auto dot = name.rfind('.');
  return dot == std::string::npos ? name : name.substr(dot + 1);
}

bool is_adapter_parameter(const std::string& name) {
  return name.find(".lora_A.") != std::string::npos || name.find(".lora_B.") != std::string::npos;
}

bool in_modules_to_save(const std::string& name, const std::vector<std::string>& prefixes) {
  for (const auto& p : prefixes)
    if (name == p || name.rfind(p + ".", 0) == 0) return true;
  return false;
}

std::vector<std::pair<std::string, Projection>> projections(LlamaForCausalLM& model) {
  std::vector<std::pair<std::string, Projection>> out;
  for (const auto& item : model->named_modules("", /*include_self=*/false)) {
    if (auto p = std::dynamic_pointer_cast<ProjectionImpl>(item.value())) out.emplace_back(item.key(), Projection(p));
  }
  return out;
}

}  // namespace

void reseed_lora_dropout(LlamaForCausalLM& model, std::uint64_t seed) {
  std::uint64_t index = 0;
  for (auto& [name, proj] : projections(model))
    if (proj->has_lora()) proj->reseed_lora_dropout(Rng(seed, {index++}).next_u64());
}

std::int64_t apply_lora(LlamaForCausalLM& model, const LoraOptions& o) {
  RAGRUSS_CHECK(o.r >= 1 && o.alpha > 0 && o.dropout >= 0 && o.dropout < 1,
                "LoRA: r " << o.r << ", alpha " << o.alpha << ", dropout " << o.dropout << " out of range");
  RAGRUSS_CHECK(!o.target_modules.empty(), "LoRA: target_modules is empty");
  std::set<std::string> matched;
  std::int64_t count = 0;
  for (auto& [name, proj] : projections(model)) {
    const std::string last = last_component(name);
    if (std::find(o.target_modules.begin(), o.target_modules.end(), last) == o.target_modules.end()) continue;
    // Each adapter has its own stream: adapters do not depend on which others exist before them.
    proj->add_lora(o.r, o.alpha, o.dropout, Rng(o.seed, {static_cast<std::uint64_t>(count)}).next_u64());
    matched.insert(last);
    ++count;
  }
  for (const auto& t : o.target_modules)
    RAGRUSS_CHECK(matched.count(t), "LoRA: target module \"" << t << "\" matches no projection of the model");
  bool saved_match = o.modules_to_save.empty();
  for (auto& p : model->named_parameters()) {
    const bool train = is_adapter_parameter(p.key()) || in_modules_to_save(p.key(), o.modules_to_save);
    saved_match = saved_match || in_modules_to_save(p.key(), o.modules_to_save);
    p.value().set_requires_grad(train);
  }
  for (const auto& m : o.modules_to_save) {
    bool any = false;
    for (auto& p : model->named_parameters()) any = any || in_modules_to_save(p.key(), {m});
    RAGRUSS_CHECK(any, "LoRA: modules_to_save entry \"" << m << "\" matches no parameter");
  }
  return count;
}

std::map<std::string, at::Tensor> lora_state(LlamaForCausalLM& model, const LoraOptions& o) {
  std::map<std::string, at::Tensor> out;
  for (auto& p : model->named_parameters()) {
    if (is_adapter_parameter(p.key()) || in_modules_to_save(p.key(), o.modules_to_save))
      out[kPeftPrefix + p.key()] = p.value().detach().to(at::kCPU).contiguous();
  }
  return out;
}

void save_lora(LlamaForCausalLM& model, const LoraOptions& o, const std::filesystem::path& dir,
               const std::string& base_model_name_or_path) {
  with_context("saving LoRA adapter to " + dir.string(), [&] {
    auto tensors = lora_state(model, o);
    RAGRUSS_CHECK(!tensors.empty(), "the model has no LoRA adapters");
    ensure_output_dir(dir);
    const double alpha_int = std::round(o.alpha);
    nlohmann::json cfg = {
        {"peft_type", "LORA"},
        {"task_type", "CAUSAL_LM"},
        {"r", o.r},
        {"lora_dropout", o.dropout},
        {"target_modules", o.target_modules},
        {"bias", "none"},
        {"fan_in_fan_out", false},
        {"inference_mode", true},
        {"init_lora_weights", true},
        {"base_model_name_or_path", base_model_name_or_path},
        {"modules_to_save", o.modules_to_save.empty() ? nlohmann::json(nullptr) : nlohmann::json(o.modules_to_save)},
        {"layers_to_transform", nullptr},
        {"layers_pattern", nullptr},
        {"rank_pattern", nlohmann::json::object()},
        {"alpha_pattern", nlohmann::json::object()},
        {"revision", nullptr},
    };
    // PEFT writes an integer lora_alpha; keep a fractional one exact.
    if (alpha_int == o.alpha)
      cfg["lora_alpha"] = static_cast<std::int64_t>(alpha_int);
    else
      cfg["lora_alpha"] = o.alpha;
    checkpoint::write_safetensors(dir / "adapter_model.safetensors", tensors, {{"format", "pt"}});
    write_file_atomic(dir / "adapter_config.json", cfg.dump(2) + "\n");
  });
}

LoraOptions read_lora_config(const std::filesystem::path& dir) {
  const auto file = dir / "adapter_config.json";
  const std::string where = file.string();
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_text_file(file));
  } catch (const nlohmann::json::exception& e) {
    RAGRUSS_FAIL(where << ": invalid JSON: " << e.what());
  }
  RAGRUSS_CHECK(j.is_object(), where << ": expected a JSON object");
  auto get = [&](const char* key) -> const nlohmann::json& {
    auto it = j.find(key);
    RAGRUSS_CHECK(it != j.end(), where << ": " << key << ": missing");
    return *it;
  };
  RAGRUSS_CHECK(get("peft_type").is_string() && get("peft_type").get<std::string>() == "LORA",
                where << ": peft_type: " << get("peft_type").dump() << " is not supported (expected \"LORA\")");
  if (auto it = j.find("bias"); it != j.end())
    RAGRUSS_CHECK(it->is_string() && it->get<std::string>() == "none",
                  where << ": bias: " << it->dump() << " is not supported (expected \"none\")");
  if (auto it = j.find("fan_in_fan_out"); it != j.end())
    RAGRUSS_CHECK(it->is_boolean() && !it->get<bool>(), where << ": fan_in_fan_out: only false is supported");
  for (const char* key : {"rank_pattern", "alpha_pattern"}) {
    auto it = j.find(key);
    RAGRUSS_CHECK(it == j.end() || it->is_null() || it->empty(),
                  where << ": " << key << ": per-module ranks are not supported");
  }
  LoraOptions o;
  RAGRUSS_CHECK(get("r").is_number_integer(), where << ": r: expected an integer, got " << get("r").dump());
  o.r = get("r").get<std::int64_t>();
  RAGRUSS_CHECK(get("lora_alpha").is_number(),
                where << ": lora_alpha: expected a number, got " << get("lora_alpha").dump());
  o.alpha = get("lora_alpha").get<double>();
  if (auto it = j.find("lora_dropout"); it != j.end() && !it->is_null()) {
    RAGRUSS_CHECK(it->is_number(), where << ": lora_dropout: expected a number, got " << it->dump());
    o.dropout = it->get<double>();
  }
  const auto& targets = get("target_modules");
  RAGRUSS_CHECK(targets.is_array(),
                where << ": target_modules: expected a list of module names, got " << targets.dump());
  o.target_modules.clear();
  for (const auto& t : targets) {
    RAGRUSS_CHECK(t.is_string(), where << ": target_modules: expected names, got " << t.dump());
    o.target_modules.push_back(t.get<std::string>());
  }
  if (auto it = j.find("modules_to_save"); it != j.end() && !it->is_null()) {
    RAGRUSS_CHECK(it->is_array(), where << ": modules_to_save: expected a list, got " << it->dump());
    for (const auto& m : *it) {
      RAGRUSS_CHECK(m.is_string(), where << ": modules_to_save: expected names, got " << m.dump());
      o.modules_to_save.push_back(m.get<std::string>());
    }
  }
  RAGRUSS_CHECK(o.r >= 1 && o.alpha > 0 && o.dropout >= 0 && o.dropout < 1, where << ": r " << o.r << ", lora_alpha "
                                                                                  << o.alpha << ", lora_dropout "
                                                                                  << o.dropout << " out of range");
  return o;
}

LoraOptions load_lora(LlamaForCausalLM& model, const std::filesystem::path& dir) {
  return with_context("loading LoRA adapter from " + dir.string(), [&] {
    LoraOptions o = read_lora_config(dir);
    const auto file = dir / "adapter_model.safetensors";
    checkpoint::SafetensorsFile st = checkpoint::read_safetensors(file);
    apply_lora(model, o);
    std::map<std::string, at::Tensor> params;
    for (auto& p : model->named_parameters())
      if (is_adapter_parameter(p.key()) || in_modules_to_save(p.key(), o.modules_to_save)) params[p.key()] = p.value();
    std::set<std::string> seen;
    torch::NoGradGuard no_grad;
    for (const auto& [key, tensor] : st.tensors) {
      RAGRUSS_CHECK(key.rfind(kPeftPrefix, 0) == 0, file.string()
                                                        << ": key " << key << " lacks the PEFT prefix " << kPeftPrefix);
      const std::string name = key.substr(kPeftPrefix.size());
      auto it = params.find(name);
      RAGRUSS_CHECK(it != params.end(), file.string() << ": " << key << " has no adapter in the model (config "
                                                      << "target_modules disagree with the tensors?)");
      RAGRUSS_CHECK(it->second.sizes() == tensor.sizes(),
                    file.string() << ": " << key << ": file " << tensor.sizes() << " vs model " << it->second.sizes());
      it->second.copy_(tensor);
      seen.insert(name);
    }
    for (const auto& [name, p] : params)
      RAGRUSS_CHECK(seen.count(name), file.string() << ": missing " << kPeftPrefix << name);
    return o;
  });
}

std::int64_t merge_lora(LlamaForCausalLM& model) {
  std::int64_t n = 0;
  for (auto& [name, proj] : projections(model)) {
    if (!proj->has_lora()) continue;
    proj->merge_lora();
    ++n;
  }
  return n;
}

void export_hf_folder(LlamaForCausalLM& model, const std::filesystem::path& dir) {
  with_context("exporting Hugging Face folder " + dir.string(), [&] {
    checkpoint::TensorMap tensors;
    for (auto& p : model->named_parameters()) {
      RAGRUSS_CHECK(!is_adapter_parameter(p.key()),
                    "the model still has LoRA adapters (" << p.key() << "): merge first");
      tensors[p.key()] = p.value().detach().to(at::kCPU).contiguous();
    }
    ensure_output_dir(dir);
    const std::string dtype = model->dtype() == at::kBFloat16 ? "bfloat16" : "float32";
    checkpoint::write_safetensors(dir / "model.safetensors", tensors, {{"format", "pt"}});
    write_file_atomic(dir / "config.json", config_to_hf_json(model->config(), dtype).dump(2) + "\n");
  });
}

}  // namespace ragruss::llm
