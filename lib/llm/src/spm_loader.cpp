// Loads the SentencePiece shim module (spm/spm_backend.h explains why it is separate).
#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "ragruss/core/error.h"
#include "spm_backend.h"

namespace ragruss::llm::spm {

namespace {

constexpr const char* kModuleName = "libragruss_llm_spm.so";

std::vector<std::filesystem::path> candidates() {
  std::vector<std::filesystem::path> out;
  if (const char* env = std::getenv("RAGRUSS_LLM_SPM_MODULE")) out.emplace_back(env);
  std::error_code ec;
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    out.push_back(exe.parent_path() / kModuleName);
    out.push_back(exe.parent_path() / ".." / "lib" / kModuleName);
    out.push_back(exe.parent_path() / ".." / "lib" / "ragruss" / kModuleName);
  }
#ifdef RAGRUSS_LLM_SPM_MODULE
  out.emplace_back(RAGRUSS_LLM_SPM_MODULE);  // the build tree
#endif
  return out;
}

}  // namespace

const Backend& backend() {
  static std::once_flag once;
  static Backend* instance = nullptr;
  static std::string failure;
  std::call_once(once, [] {
    std::string tried;
    for (const auto& path : candidates()) {
      if (!std::filesystem::exists(path)) {
        tried += " " + path.string();
        continue;
      }
      // Own symbol scope: the module's protobuf-lite must not meet libtorch's libprotobuf.
      void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND);
      if (!handle) {
        failure = std::string("cannot load the SentencePiece module ") + path.string() + ": " + ::dlerror();
        return;
      }
      auto* factory = reinterpret_cast<Backend* (*)()>(::dlsym(handle, "ragruss_llm_spm_backend"));
      if (!factory) {
        failure = "the SentencePiece module " + path.string() + " lacks ragruss_llm_spm_backend";
        return;
      }
      instance = factory();
      return;
    }
    failure = std::string("the SentencePiece module ") + kModuleName +
              " was not found (set RAGRUSS_LLM_SPM_MODULE; looked at" + tried + ")";
  });
  RAGRUSS_CHECK(instance, failure);
  return *instance;
}

}  // namespace ragruss::llm::spm
