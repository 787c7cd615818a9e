// A restricted pickle virtual machine for torch.save state dicts. Values live in an arena and refer to
// each other by index, so memo sharing, self-references and deep nesting cannot leak or overflow the
// C++ stack; every read is bounds-checked against the input.
#include "ragruss/checkpoint/pickle.h"

#include <torch/torch.h>

#include <cstring>
#include <limits>
#include <unordered_map>

#include "ragruss/core/error.h"

namespace ragruss::checkpoint {

namespace {

enum class Kind : std::uint8_t { None, Bool, Int, Float, Str, Tuple, List, Dict, Global, Storage, Tensor };

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::None:
      return "None";
    case Kind::Bool:
      return "bool";
    case Kind::Int:
      return "int";
    case Kind::Float:
      return "float";
    case Kind::Str:
      return "str";
    case Kind::Tuple:
      return "tuple";
    case Kind::List:
      return "list";
    case Kind::Dict:
      return "dict";
    case Kind::Global:
      return "global";
    case Kind::Storage:
      return "storage";
    case Kind::Tensor:
      return "tensor";
  }
  return "?";
}

using Id = std::uint32_t;

struct Value {
  Kind kind = Kind::None;
  std::int64_t i = 0;                 // Int, Bool; Storage: element count
  double f = 0;                       // Float
  std::string s;                      // Str; Global: "module.name"; Storage: record key
  std::vector<Id> items;              // Tuple, List; Dict: key, value, key, value...
  at::ScalarType dtype = at::kFloat;  // Storage
  std::uint32_t tensor = 0;           // Tensor: index into tensors_
};

// Storage globals and their dtypes.
struct StorageType {
  const char* name;
  at::ScalarType dtype;
};
const StorageType kStorageTypes[] = {
    {"torch.FloatStorage", at::kFloat},   {"torch.HalfStorage", at::kHalf}, {"torch.BFloat16Storage", at::kBFloat16},
    {"torch.DoubleStorage", at::kDouble}, {"torch.LongStorage", at::kLong}, {"torch.IntStorage", at::kInt},
    {"torch.ShortStorage", at::kShort},   {"torch.CharStorage", at::kChar}, {"torch.ByteStorage", at::kByte},
    {"torch.BoolStorage", at::kBool},
};

const char* const kCallables[] = {
    "collections.OrderedDict",
    "torch._utils._rebuild_tensor",
    "torch._utils._rebuild_tensor_v2",
    "torch._utils._rebuild_parameter",
    "torch._utils._rebuild_parameter_with_state",
    "torch.jit._pickle.restore_type_tag",  // torch::pickle_save's typed containers: (value, type name)
};

bool is_allowed_global(const std::string& name) {
  for (const auto& st : kStorageTypes)
    if (name == st.name) return true;
  for (const char* c : kCallables)
    if (name == c) return true;
  return false;
}

class Unpickler {
 public:
  Unpickler(std::string_view data, const StorageLoader& loader, const UnpicklerLimits& limits)
      : data_(data), loader_(loader), limits_(limits) {}

  Id run() {
    for (;;) {
      const std::size_t at = pos_;
      const std::uint8_t op = u8();
      if (op == '.') {  // STOP
        RAGRUSS_CHECK(marks_.empty(), "pickle STOP with " << marks_.size() << " MARKs still open");
        RAGRUSS_CHECK(stack_.size() == 1, "pickle STOP with " << stack_.size() << " values on the stack (expected 1)");
        return stack_.back();
      }
      try {
        step(op);
      } catch (const Error& e) {
        throw Error(std::string(e.what()) + " (opcode 0x" + hex(op) + " at byte " + std::to_string(at) + ")", e.kind());
      }
    }
  }

  const Value& value(Id id) const { return values_[id]; }
  std::size_t value_count() const { return values_.size(); }
  const at::Tensor& tensor(const Value& v) const { return tensors_[v.tensor]; }

 private:
  static std::string hex(std::uint8_t b) {
    const char* d = "0123456789abcdef";
    return {d[b >> 4], d[b & 15]};
  }

  // ---- input ----
  void need(std::size_t n) const {
    RAGRUSS_CHECK(n <= data_.size() - pos_,
                  "pickle truncated: needs " << n << " more bytes at byte " << pos_ << " of " << data_.size());
  }
  std::uint8_t u8() {
    need(1);
    return static_cast<std::uint8_t>(data_[pos_++]);
  }
  std::uint64_t uint_le(std::size_t n) {
    need(n);
    std::uint64_t v = 0;
    for (std::size_t k = 0; k < n; ++k)
      v |= static_cast<std::uint64_t>(static_cast<std::uint8_t>(data_[pos_ + k])) << (8 * k);
    pos_ += n;
    return v;
  }
  std::string bytes(std::uint64_t n) {
    RAGRUSS_CHECK(n <= limits_.max_string_bytes, "pickle string of " << n << " bytes exceeds the limit");
    need(n);
    std::string s(data_.substr(pos_, n));
    pos_ += n;
    return s;
  }
  std::string line() {
    const std::size_t end = data_.find('\n', pos_);
    RAGRUSS_CHECK(end != std::string_view::npos && end - pos_ <= 1024, "pickle GLOBAL name not terminated");
    std::string s(data_.substr(pos_, end - pos_));
    pos_ = end + 1;
    return s;
  }

  // ---- values ----
  Id make(Value v) {
    RAGRUSS_CHECK(values_.size() < limits_.max_values, "pickle creates more than " << limits_.max_values << " values");
    values_.push_back(std::move(v));
    return static_cast<Id>(values_.size() - 1);
  }
  Id make_int(std::int64_t i) {
    Value v;
    v.kind = Kind::Int;
    v.i = i;
    return make(std::move(v));
  }
  Id make_str(std::string s) {
    Value v;
    v.kind = Kind::Str;
    v.s = std::move(s);
    return make(std::move(v));
  }
  void push(Id id) {
    RAGRUSS_CHECK(stack_.size() < limits_.max_stack, "pickle stack deeper than " << limits_.max_stack);
    stack_.push_back(id);
  }
  std::size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  Id pop() {
    RAGRUSS_CHECK(stack_.size() > floor(), "pickle stack underflow");
    const Id id = stack_.back();
    stack_.pop_back();
    return id;
  }
  Id top() const {
    RAGRUSS_CHECK(stack_.size() > floor(), "pickle stack underflow");
    return stack_.back();
  }
  // Values above the last MARK, which is removed.
  std::vector<Id> pop_mark() {
    RAGRUSS_CHECK(!marks_.empty(), "pickle uses a MARK that was never set");
    const std::size_t m = marks_.back();
    marks_.pop_back();
    std::vector<Id> items(stack_.begin() + static_cast<std::ptrdiff_t>(m), stack_.end());
    stack_.resize(m);
    return items;
  }
  Value& as(Id id, Kind kind, const char* what) {
    Value& v = values_[id];
    RAGRUSS_CHECK(v.kind == kind, what << ": expected " << kind_name(kind) << ", got " << kind_name(v.kind));
    return v;
  }
  std::int64_t as_int(Id id, const char* what) { return as(id, Kind::Int, what).i; }

  Id make_seq(Kind kind, std::vector<Id> items) {
    Value v;
    v.kind = kind;
    v.items = std::move(items);
    return make(std::move(v));
  }
  void memo_put(std::uint64_t index) {
    const Id id = top();
    RAGRUSS_CHECK(memo_.size() < limits_.max_memo || memo_.count(index),
                  "pickle memo exceeds " << limits_.max_memo << " entries");
    memo_[index] = id;
  }
  void memo_get(std::uint64_t index) {
    const auto it = memo_.find(index);
    RAGRUSS_CHECK(it != memo_.end(), "pickle memo key " << index << " not defined");
    push(it->second);
  }
  void global(std::string module, std::string name) {
    const std::string full = module + "." + name;
    RAGRUSS_CHECK(is_allowed_global(full),
                  "pickle references disallowed global '"
                      << full << "' (only tensor rebuilds, typed storages and OrderedDict are allowed)");
    Value v;
    v.kind = Kind::Global;
    v.s = full;
    push(make(std::move(v)));
  }
  void add_items(Id target, const std::vector<Id>& items, bool dict) {
    Value& t = values_[target];
    if (dict) {
      RAGRUSS_CHECK(t.kind == Kind::Dict, "pickle SETITEM(S) on a " << kind_name(t.kind));
      RAGRUSS_CHECK(items.size() % 2 == 0, "pickle SETITEMS with an odd number of values");
    } else {
      RAGRUSS_CHECK(t.kind == Kind::List, "pickle APPEND(S) on a " << kind_name(t.kind));
    }
    RAGRUSS_CHECK(t.items.size() + items.size() <= limits_.max_values, "pickle container too large");
    t.items.insert(t.items.end(), items.begin(), items.end());
  }

  void step(std::uint8_t op) {
    switch (op) {
      case 0x80: {  // PROTO
        const std::uint8_t proto = u8();
        RAGRUSS_CHECK(proto >= 2 && proto <= 5, "unsupported pickle protocol " << int(proto));
        break;
      }
      case 0x95:
        uint_le(8);
        break;  // FRAME: a length hint only
      case '(':
        marks_.push_back(stack_.size());
        break;  // MARK
      case '0':
        pop();
        break;  // POP
      case '1':
        pop_mark();
        break;  // POP_MARK
      case '2':
        push(top());
        break;  // DUP
      case 'N':
        push(make(Value{}));
        break;  // NONE
      case 0x88:
      case 0x89: {  // NEWTRUE / NEWFALSE
        Value v;
        v.kind = Kind::Bool;
        v.i = op == 0x88;
        push(make(std::move(v)));
        break;
      }
      case 'J':
        push(make_int(static_cast<std::int32_t>(uint_le(4))));
        break;  // BININT
      case 'K':
        push(make_int(static_cast<std::int64_t>(uint_le(1))));
        break;  // BININT1
      case 'M':
        push(make_int(static_cast<std::int64_t>(uint_le(2))));
        break;  // BININT2
      case 0x8a:
      case 0x8b: {  // LONG1 / LONG4: little-endian two's complement
        const std::uint64_t n = uint_le(op == 0x8a ? 1 : 4);
        RAGRUSS_CHECK(n <= 8, "pickle integer of " << n << " bytes does not fit 64 bits");
        std::uint64_t v = n ? uint_le(n) : 0;
        if (n > 0 && n < 8 && (v >> (8 * n - 1)) & 1) v |= ~std::uint64_t{0} << (8 * n);
        push(make_int(static_cast<std::int64_t>(v)));
        break;
      }
      case 'G': {  // BINFLOAT: big-endian double
        need(8);
        std::uint64_t bits = 0;
        for (int k = 0; k < 8; ++k) bits = (bits << 8) | static_cast<std::uint8_t>(data_[pos_ + k]);
        pos_ += 8;
        Value v;
        v.kind = Kind::Float;
        std::memcpy(&v.f, &bits, 8);
        push(make(std::move(v)));
        break;
      }
      case 'X':
        push(make_str(bytes(uint_le(4))));
        break;  // BINUNICODE
      case 0x8c:
        push(make_str(bytes(uint_le(1))));
        break;  // SHORT_BINUNICODE
      case 0x8d:
        push(make_str(bytes(uint_le(8))));
        break;  // BINUNICODE8
      case 'T':
        push(make_str(bytes(uint_le(4))));
        break;  // BINSTRING (protocol 2 str)
      case 'U':
        push(make_str(bytes(uint_le(1))));
        break;  // SHORT_BINSTRING
      case ')':
        push(make_seq(Kind::Tuple, {}));
        break;  // EMPTY_TUPLE
      case 't':
        push(make_seq(Kind::Tuple, pop_mark()));
        break;  // TUPLE
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1..3
        std::vector<Id> items(op - 0x84);
        for (std::size_t k = items.size(); k-- > 0;) items[k] = pop();
        push(make_seq(Kind::Tuple, std::move(items)));
        break;
      }
      case ']':
        push(make_seq(Kind::List, {}));
        break;  // EMPTY_LIST
      case 'l':
        push(make_seq(Kind::List, pop_mark()));
        break;  // LIST
      case '}':
        push(make_seq(Kind::Dict, {}));
        break;     // EMPTY_DICT
      case 'd': {  // DICT
        std::vector<Id> items = pop_mark();
        RAGRUSS_CHECK(items.size() % 2 == 0, "pickle DICT with an odd number of values");
        push(make_seq(Kind::Dict, std::move(items)));
        break;
      }
      case 'a': {  // APPEND
        const Id v = pop();
        add_items(top(), {v}, false);
        break;
      }
      case 'e': {  // APPENDS
        const std::vector<Id> items = pop_mark();
        add_items(top(), items, false);
        break;
      }
      case 's': {  // SETITEM
        const Id v = pop();
        const Id k = pop();
        add_items(top(), {k, v}, true);
        break;
      }
      case 'u': {  // SETITEMS
        const std::vector<Id> items = pop_mark();
        add_items(top(), items, true);
        break;
      }
      case 'q':
        memo_put(uint_le(1));
        break;  // BINPUT
      case 'r':
        memo_put(uint_le(4));
        break;  // LONG_BINPUT
      case 0x94:
        memo_put(memo_.size());
        break;  // MEMOIZE
      case 'h':
        memo_get(uint_le(1));
        break;  // BINGET
      case 'j':
        memo_get(uint_le(4));
        break;     // LONG_BINGET
      case 'c': {  // GLOBAL
        std::string module = line();
        std::string name = line();
        global(std::move(module), std::move(name));
        break;
      }
      case 0x93: {  // STACK_GLOBAL
        const Id name = pop();
        const Id module = pop();
        global(as(module, Kind::Str, "STACK_GLOBAL module").s, as(name, Kind::Str, "STACK_GLOBAL name").s);
        break;
      }
      case 'R': {  // REDUCE
        const Id args = pop();
        const Id callable = pop();
        push(reduce(as(callable, Kind::Global, "REDUCE callable").s, as(args, Kind::Tuple, "REDUCE arguments").items));
        break;
      }
      case 'b': {  // BUILD
        const Id state = pop();
        const Value& target = values_[top()];
        // OrderedDict state carries only attributes such as state_dict()'s `_metadata` (module versions).
        RAGRUSS_CHECK(
            target.kind == Kind::Dict && (values_[state].kind == Kind::Dict || values_[state].kind == Kind::None),
            "pickle BUILD on a " << kind_name(target.kind) << " is not supported");
        break;
      }
      case 'Q': {  // BINPERSID
        const Id pid = pop();
        push(persistent_load(as(pid, Kind::Tuple, "persistent id").items));
        break;
      }
      default:
        RAGRUSS_FAIL("unsupported pickle opcode 0x" << hex(op));
    }
  }

  // ('storage', torch.XStorage, key, location, numel) -> a flat typed storage tensor.
  Id persistent_load(std::vector<Id> pid) {  // by value: make() may move the arena
    RAGRUSS_CHECK(pid.size() == 5, "persistent id with " << pid.size() << " fields (expected 5)");
    RAGRUSS_CHECK(as(pid[0], Kind::Str, "persistent id tag").s == "storage", "persistent id is not a storage");
    const std::string& type = as(pid[1], Kind::Global, "storage type").s;
    const StorageType* st = nullptr;
    for (const auto& t : kStorageTypes)
      if (type == t.name) st = &t;
    RAGRUSS_CHECK(st, "persistent id names '" << type << "', which is not a storage type");
    const std::string key = as(pid[2], Kind::Str, "storage key").s;
    RAGRUSS_CHECK(!key.empty() && key.size() <= 64 &&
                      key.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_") ==
                          std::string::npos,
                  "storage key '" << key << "' is not a plain record name");
    as(pid[3], Kind::Str, "storage location");
    const std::int64_t numel = as_int(pid[4], "storage size");
    RAGRUSS_CHECK(numel >= 0, "storage '" << key << "' has negative size " << numel);
    Value v;
    v.kind = Kind::Storage;
    v.s = key;
    v.i = numel;
    v.dtype = st->dtype;
    return make(std::move(v));
  }

  // The flat (numel,) tensor of a storage, loaded once per key so views share memory.
  at::Tensor storage_tensor(const Value& st) {
    const auto it = storages_.find(st.s);
    if (it != storages_.end()) {
      RAGRUSS_CHECK(it->second.scalar_type() == st.dtype && it->second.numel() == st.i,
                    "storage '" << st.s << "' is used with different types or sizes");
      return it->second;
    }
    const std::uint64_t elem = c10::elementSize(st.dtype);
    RAGRUSS_CHECK(static_cast<std::uint64_t>(st.i) <= std::numeric_limits<std::uint64_t>::max() / elem,
                  "storage '" << st.s << "' size overflows");
    at::Tensor raw = loader_(st.s);
    RAGRUSS_CHECK(raw.defined() && raw.scalar_type() == at::kByte && raw.dim() == 1 && raw.is_contiguous(),
                  "storage loader returned a malformed buffer for '" << st.s << "'");
    const std::uint64_t nbytes = static_cast<std::uint64_t>(st.i) * elem;
    RAGRUSS_CHECK(static_cast<std::uint64_t>(raw.numel()) == nbytes,
                  "storage record data/" << st.s << " has " << raw.numel() << " bytes but " << st.i << " elements of "
                                         << c10::toString(st.dtype) << " need " << nbytes);
    at::Tensor typed;
    const auto options = at::TensorOptions().dtype(st.dtype);
    if (nbytes == 0) {
      typed = at::empty({0}, options);
    } else if (reinterpret_cast<std::uintptr_t>(raw.data_ptr()) % elem == 0) {
      typed = torch::from_blob(
          raw.data_ptr(), {st.i}, [raw](void*) {}, options);
    } else {
      typed = at::empty({st.i}, options);
      std::memcpy(typed.data_ptr(), raw.data_ptr(), nbytes);
    }
    if (st.dtype == at::kBool) {
      const std::uint8_t* b = static_cast<const std::uint8_t*>(raw.data_ptr());
      for (std::uint64_t k = 0; k < nbytes; ++k)
        RAGRUSS_CHECK(b[k] <= 1, "storage '" << st.s << "': bool byte " << int(b[k]) << " is neither 0 nor 1");
    }
    storages_.emplace(st.s, typed);
    return typed;
  }

  std::vector<std::int64_t> int_tuple(Id id, const char* what) {
    const Value& v = values_[id];
    RAGRUSS_CHECK(v.kind == Kind::Tuple || v.kind == Kind::List,
                  what << ": expected a tuple, got " << kind_name(v.kind));
    RAGRUSS_CHECK(v.items.size() <= 64, what << ": " << v.items.size() << " dimensions");
    std::vector<std::int64_t> out;
    for (Id item : v.items) out.push_back(as_int(item, what));
    return out;
  }

  // storage[offset] viewed with size and stride, every element inside the storage.
  Id rebuild_tensor(const std::vector<Id>& args) {
    const Value& st = as(args[0], Kind::Storage, "rebuilt tensor storage");
    const std::int64_t offset = as_int(args[1], "storage offset");
    const auto size = int_tuple(args[2], "tensor size");
    const auto stride = int_tuple(args[3], "tensor stride");
    RAGRUSS_CHECK(size.size() == stride.size(),
                  "tensor size has " << size.size() << " dimensions, stride " << stride.size());
    RAGRUSS_CHECK(offset >= 0, "negative storage offset " << offset);
    bool empty = false;
    for (std::size_t d = 0; d < size.size(); ++d) {
      RAGRUSS_CHECK(size[d] >= 0 && stride[d] >= 0, "negative size or stride in dimension " << d);
      empty = empty || size[d] == 0;
    }
    at::Tensor storage = storage_tensor(st);
    if (!empty) {
      // Last element's index, checked without overflow: offset + sum((size-1) * stride) < numel.
      std::uint64_t last = static_cast<std::uint64_t>(offset);
      const std::uint64_t limit = static_cast<std::uint64_t>(storage.numel());
      for (std::size_t d = 0; d < size.size(); ++d) {
        const std::uint64_t extent = static_cast<std::uint64_t>(size[d] - 1);
        const std::uint64_t s = static_cast<std::uint64_t>(stride[d]);
        RAGRUSS_CHECK(s == 0 || extent <= limit / s, "tensor view runs past its storage '" << st.s << "'");
        last += extent * s;
        RAGRUSS_CHECK(last < limit, "tensor view runs past its storage '" << st.s << "' of " << limit << " elements");
      }
      RAGRUSS_CHECK(last < limit, "tensor view runs past its storage '" << st.s << "' of " << limit << " elements");
    }
    at::Tensor t = empty ? at::empty(size, storage.options()) : storage.as_strided(size, stride, offset);
    tensors_.push_back(std::move(t));
    Value v;
    v.kind = Kind::Tensor;
    v.tensor = static_cast<std::uint32_t>(tensors_.size() - 1);
    return make(std::move(v));
  }

  Id reduce(std::string callable, std::vector<Id> args) {  // by value: make() may move the arena
    if (callable == "collections.OrderedDict") {
      RAGRUSS_CHECK(args.empty(), "OrderedDict called with " << args.size() << " arguments");
      return make_seq(Kind::Dict, {});
    }
    if (callable == "torch._utils._rebuild_tensor_v2") {
      // (storage, offset, size, stride, requires_grad, backward_hooks[, metadata])
      RAGRUSS_CHECK(args.size() == 6 || args.size() == 7, "_rebuild_tensor_v2 with " << args.size() << " arguments");
      return rebuild_tensor(args);
    }
    if (callable == "torch._utils._rebuild_tensor") {
      RAGRUSS_CHECK(args.size() == 4, "_rebuild_tensor with " << args.size() << " arguments");
      return rebuild_tensor(args);
    }
    if (callable == "torch._utils._rebuild_parameter" || callable == "torch._utils._rebuild_parameter_with_state") {
      // (data, requires_grad, backward_hooks[, state]): the parameter is its data here.
      const std::size_t n = callable == "torch._utils._rebuild_parameter" ? 3 : 4;
      RAGRUSS_CHECK(args.size() == n, callable << " with " << args.size() << " arguments");
      as(args[0], Kind::Tensor, "parameter data");
      return args[0];
    }
    if (callable == "torch.jit._pickle.restore_type_tag") {
      RAGRUSS_CHECK(args.size() == 2, "restore_type_tag with " << args.size() << " arguments");
      as(args[1], Kind::Str, "restore_type_tag type name");
      return args[0];
    }
    RAGRUSS_FAIL("pickle calls '" << callable << "', which is not callable here");
  }

  std::string_view data_;
  const StorageLoader& loader_;
  UnpicklerLimits limits_;
  std::size_t pos_ = 0;
  std::vector<Value> values_;
  std::vector<at::Tensor> tensors_;
  std::vector<Id> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<std::uint64_t, Id> memo_;
  std::unordered_map<std::string, at::Tensor> storages_;
};

// `entries_left`: entries this walk may still visit. The memo lets one dict appear under many keys
// (d_i = {a: d_(i-1), b: d_(i-1)} is 2^i paths from a few bytes), so the walk is bounded by the
// values the pickle created, which a state dict without such sharing never exceeds, plus the nesting
// limit (a dict that contains itself is reported as too deep).
void flatten(const Unpickler& u, const Value& dict, const std::string& prefix, std::size_t depth,
             const UnpicklerLimits& limits, std::size_t& entries_left, TensorMap& out) {
  RAGRUSS_CHECK(depth <= limits.max_nesting, "state dict nested deeper than " << limits.max_nesting << " levels");
  for (std::size_t k = 0; k + 1 < dict.items.size(); k += 2) {
    RAGRUSS_CHECK(entries_left > 0,
                  "state dict has more entries than the pickle has values (one dict shared under "
                  "many keys: a memo bomb?)");
    --entries_left;
    const Value& key = u.value(dict.items[k]);
    const Value& val = u.value(dict.items[k + 1]);
    std::string name;
    if (key.kind == Kind::Str) {
      name = key.s;
    } else if (key.kind == Kind::Int) {
      name = std::to_string(key.i);
    } else {
      RAGRUSS_FAIL("state dict key under '" << prefix << "' is a " << kind_name(key.kind) << ", not a string");
    }
    name = prefix + name;
    switch (val.kind) {
      case Kind::Tensor: {
        const bool inserted = out.emplace(name, u.tensor(val)).second;
        RAGRUSS_CHECK(inserted, "state dict has tensor '" << name << "' twice");
        break;
      }
      case Kind::Dict:
        flatten(u, val, name + ".", depth + 1, limits, entries_left, out);
        break;
      case Kind::None:
      case Kind::Bool:
      case Kind::Int:
      case Kind::Float:
      case Kind::Str:
        break;  // training counters and notes, not weights
      default:
        RAGRUSS_FAIL("state dict entry '" << name << "' is a " << kind_name(val.kind) << ", not a tensor or dict");
    }
  }
}

}  // namespace

TensorMap unpickle_state_dict(std::string_view pickle, const StorageLoader& load_storage, const std::string& what,
                              const UnpicklerLimits& limits) {
  return with_context(what, [&] {
    Unpickler u(pickle, load_storage, limits);
    const Id root = u.run();
    const Value& v = u.value(root);
    RAGRUSS_CHECK(v.kind == Kind::Dict, "the pickle holds a " << kind_name(v.kind) << ", not a state dict");
    TensorMap out;
    std::size_t entries_left = u.value_count() + limits.max_nesting + 1;
    flatten(u, v, "", 0, limits, entries_left, out);
    return out;
  });
}

}  // namespace ragruss::checkpoint
