// Copying a TensorMap into a module's parameters and buffers, strictly by name and shape.
#include <torch/torch.h>

#include <algorithm>
#include <set>
#include <sstream>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"

namespace ragruss::checkpoint {

namespace {

std::string shape_text(at::IntArrayRef sizes) {
  std::ostringstream os;
  os << "(";
  for (std::size_t i = 0; i < sizes.size(); ++i) os << (i ? ", " : "") << sizes[i];
  os << ")";
  return os.str();
}

void append_names(std::ostringstream& os, const char* label, const std::vector<std::string>& names,
                  std::size_t max_names) {
  if (names.empty()) return;
  if (os.tellp() > 0) os << "; ";
  os << names.size() << " " << label << " (";
  for (std::size_t i = 0; i < names.size() && i < max_names; ++i) os << (i ? ", " : "") << names[i];
  if (names.size() > max_names) os << ", ... " << (names.size() - max_names) << " more";
  os << ")";
}

// Parameters then buffers; a name listed twice keeps the parameter.
std::vector<std::pair<std::string, at::Tensor>> module_entries(const torch::nn::Module& module) {
  std::vector<std::pair<std::string, at::Tensor>> entries;
  std::set<std::string> seen;
  for (const auto& item : module.named_parameters(/*recurse=*/true))
    if (seen.insert(item.key()).second) entries.emplace_back(item.key(), item.value());
  for (const auto& item : module.named_buffers(/*recurse=*/true))
    if (seen.insert(item.key()).second) entries.emplace_back(item.key(), item.value());
  return entries;
}

}  // namespace

std::string LoadReport::describe(std::size_t max_names) const {
  if (ok()) return "all names and shapes match";
  std::ostringstream os;
  append_names(os, "missing", missing, max_names);
  append_names(os, "unexpected", unexpected, max_names);
  append_names(os, "shape mismatches", mismatched, max_names);
  return os.str();
}

LoadReport load_into(torch::nn::Module& module, const TensorMap& tensors, bool strict,
                     const std::vector<std::string>& ignore_missing) {
  LoadReport report;
  const auto entries = module_entries(module);
  const std::set<std::string> ignore(ignore_missing.begin(), ignore_missing.end());
  std::set<std::string> module_names;
  std::vector<std::pair<at::Tensor, at::Tensor>> copies;  // (destination, source)
  for (const auto& [name, dest] : entries) {
    module_names.insert(name);
    const auto it = tensors.find(name);
    if (it == tensors.end()) {
      if (!ignore.count(name)) report.missing.push_back(name);
      continue;
    }
    const at::Tensor& src = it->second;
    if (!src.defined() || src.sizes() != dest.sizes()) {
      report.mismatched.push_back(name + ": file " + (src.defined() ? shape_text(src.sizes()) : "undefined") +
                                  " vs module " + shape_text(dest.sizes()));
      continue;
    }
    copies.emplace_back(dest, src);
  }
  for (const auto& [name, tensor] : tensors)
    if (!module_names.count(name)) report.unexpected.push_back(name);
  // Nothing is modified when a strict load fails: the module stays as it was.
  if (strict && !report.ok()) RAGRUSS_FAIL("loading weights into the module: " << report.describe());
  torch::NoGradGuard no_grad;
  for (auto& [dest, src] : copies) dest.copy_(src);  // copy_ converts dtype and device
  return report;
}

TensorMap state_of(const torch::nn::Module& module) {
  TensorMap out;
  for (const auto& [name, tensor] : module_entries(module)) out.emplace(name, tensor.detach());
  return out;
}

}  // namespace ragruss::checkpoint
