#include "mapglue/core/torch_checkpoint.h"

#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <utility>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"

namespace mapglue {

namespace {

// One value on the pickle machine's stack. Containers are shared, as pickle's memo requires (a
// dict fetched from the memo and filled by SETITEMS is the same dict).
struct Value;
using ValuePtr = std::shared_ptr<Value>;
struct Value {
  enum class Kind { kNone, kBool, kInt, kFloat, kString, kTuple, kList, kDict, kGlobal, kStorage, kTensor, kMark };
  Kind kind = Kind::kNone;
  int64_t i = 0;
  double f = 0;
  std::string s, name;          // kString: s; kGlobal: module s, class name
  std::vector<ValuePtr> items;  // kTuple/kList: elements; kDict: key, value, key, value, ...
  torch::Tensor tensor;         // kStorage: the 1-d storage; kTensor: the tensor
};

ValuePtr Make(Value::Kind kind) {
  auto v = std::make_shared<Value>();
  v->kind = kind;
  return v;
}

torch::ScalarType StorageType(const std::string& name, const std::string& file) {
  static const std::map<std::string, torch::ScalarType> types = {
      {"FloatStorage", torch::kFloat32},     {"DoubleStorage", torch::kFloat64}, {"HalfStorage", torch::kFloat16},
      {"BFloat16Storage", torch::kBFloat16}, {"LongStorage", torch::kInt64},     {"IntStorage", torch::kInt32},
      {"ShortStorage", torch::kInt16},       {"CharStorage", torch::kInt8},      {"ByteStorage", torch::kUInt8},
      {"BoolStorage", torch::kBool}};
  const auto it = types.find(name);
  Require(it != types.end(), file, ": unsupported storage type torch.", name);
  return it->second;
}

class Unpickler {
 public:
  Unpickler(const std::string& path, caffe2::serialize::PyTorchStreamReader* reader, std::vector<uint8_t> data)
      : path_(path), reader_(reader), data_(std::move(data)) {}

  ValuePtr Run() {
    while (true) {
      const uint8_t op = U8();
      switch (op) {
        case 0x80: U8(); break;      // PROTO
        case 0x95: Bytes(8); break;  // FRAME
        case '.': return Pop();      // STOP
        case '(': Push(Make(Value::Kind::kMark)); break;
        case '0': Pop(); break;  // POP
        case 'N': Push(Make(Value::Kind::kNone)); break;
        case 0x88:
        case 0x89: {  // NEWTRUE, NEWFALSE
          auto v = Make(Value::Kind::kBool);
          v->i = op == 0x88;
          Push(v);
        } break;
        case 'K': PushInt(U8()); break;                                                // BININT1
        case 'M': PushInt(Le(2)); break;                                               // BININT2
        case 'J': PushInt(static_cast<int32_t>(static_cast<uint32_t>(Le(4)))); break;  // BININT
        case 0x8a: {                                                                   // LONG1
          const size_t n = U8();
          Require(n <= 8, path_, ": integer of ", n, " bytes in the pickle");
          uint64_t u = Le(n);
          if (n > 0 && n < 8 && (u >> (8 * n - 1)) & 1) u |= ~uint64_t{0} << (8 * n);  // sign-extend
          PushInt(static_cast<int64_t>(u));
        } break;
        case 'G': {  // BINFLOAT, big-endian
          uint64_t u = 0;
          for (uint8_t b : Bytes(8)) u = (u << 8) | b;
          auto v = Make(Value::Kind::kFloat);
          std::memcpy(&v->f, &u, sizeof u);
          Push(v);
        } break;
        case 'X': PushString(Le(4)); break;  // BINUNICODE
        case 0x8c: PushString(U8()); break;  // SHORT_BINUNICODE
        case 'c': {                          // GLOBAL
          auto v = Make(Value::Kind::kGlobal);
          v->s = Line();
          v->name = Line();
          Push(v);
        } break;
        case 0x93: {  // STACK_GLOBAL
          auto v = Make(Value::Kind::kGlobal);
          v->name = Pop()->s;
          v->s = Pop()->s;
          Push(v);
        } break;
        case 'q': memo_[U8()] = Top(); break;           // BINPUT
        case 'r': memo_[Le(4)] = Top(); break;          // LONG_BINPUT
        case 0x94: memo_[memo_.size()] = Top(); break;  // MEMOIZE
        case 'h': Push(Memo(U8())); break;              // BINGET
        case 'j': Push(Memo(Le(4))); break;             // LONG_BINGET
        case ')': Push(Make(Value::Kind::kTuple)); break;
        case 't': {
          auto v = Make(Value::Kind::kTuple);
          v->items = PopToMark();
          Push(v);
        } break;
        case 0x85:
        case 0x86:
        case 0x87: {  // TUPLE1..3
          auto v = Make(Value::Kind::kTuple);
          v->items.resize(op - 0x84);
          for (size_t k = v->items.size(); k-- > 0;) v->items[k] = Pop();
          Push(v);
        } break;
        case ']': Push(Make(Value::Kind::kList)); break;
        case 'a': {  // APPEND
          ValuePtr x = Pop();
          Expect(Top(), Value::Kind::kList, "APPEND")->items.push_back(x);
        } break;
        case 'e': {  // APPENDS
          std::vector<ValuePtr> xs = PopToMark();
          auto& items = Expect(Top(), Value::Kind::kList, "APPENDS")->items;
          items.insert(items.end(), xs.begin(), xs.end());
        } break;
        case '}': Push(Make(Value::Kind::kDict)); break;
        case 's': {  // SETITEM
          ValuePtr value = Pop(), key = Pop();
          auto& items = Expect(Top(), Value::Kind::kDict, "SETITEM")->items;
          items.push_back(key), items.push_back(value);
        } break;
        case 'u': {  // SETITEMS
          std::vector<ValuePtr> kv = PopToMark();
          Require(kv.size() % 2 == 0, path_, ": odd SETITEMS in the pickle");
          auto& items = Expect(Top(), Value::Kind::kDict, "SETITEMS")->items;
          items.insert(items.end(), kv.begin(), kv.end());
        } break;
        case 'Q': Push(PersistentLoad(Pop())); break;  // BINPERSID
        case 'R': {                                    // REDUCE
          ValuePtr args = Expect(Pop(), Value::Kind::kTuple, "REDUCE arguments");
          Push(Reduce(Expect(Pop(), Value::Kind::kGlobal, "REDUCE"), args->items));
        } break;
        case 'b': {  // BUILD: only a state dict's `_metadata` (and other attributes of a dict) are expected
          Pop();
          Expect(Top(), Value::Kind::kDict, "BUILD");
        } break;
        default: {
          char hex[8];
          std::snprintf(hex, sizeof hex, "0x%02x", op);
          Fail(path_, ": unsupported pickle opcode ", hex, " at byte ", pos_ - 1,
               " (not a torch.save state dict of tensors?)");
        }
      }
    }
  }

 private:
  uint8_t U8() {
    Require(pos_ < data_.size(), path_, ": the pickle data.pkl ends early");
    return data_[pos_++];
  }
  std::vector<uint8_t> Bytes(size_t n) {
    Require(n <= data_.size() - pos_, path_, ": the pickle data.pkl ends early");
    std::vector<uint8_t> b(data_.begin() + static_cast<std::ptrdiff_t>(pos_),
                           data_.begin() + static_cast<std::ptrdiff_t>(pos_ + n));
    pos_ += n;
    return b;
  }
  uint64_t Le(size_t n) {
    uint64_t u = 0;
    const std::vector<uint8_t> b = Bytes(n);
    for (size_t k = 0; k < n; ++k) u |= static_cast<uint64_t>(b[k]) << (8 * k);
    return u;
  }
  std::string Line() {
    std::string s;
    for (char c; (c = static_cast<char>(U8())) != '\n';) s += c;
    return s;
  }
  void Push(ValuePtr v) { stack_.push_back(std::move(v)); }
  void PushInt(int64_t i) {
    auto v = Make(Value::Kind::kInt);
    v->i = i;
    Push(v);
  }
  void PushString(size_t n) {
    auto v = Make(Value::Kind::kString);
    const std::vector<uint8_t> b = Bytes(n);
    v->s.assign(b.begin(), b.end());
    Push(v);
  }
  ValuePtr Pop() {
    Require(!stack_.empty(), path_, ": malformed pickle (stack underflow)");
    ValuePtr v = stack_.back();
    stack_.pop_back();
    return v;
  }
  const ValuePtr& Top() const {
    Require(!stack_.empty(), path_, ": malformed pickle (empty stack)");
    return stack_.back();
  }
  ValuePtr Memo(uint64_t key) const {
    const auto it = memo_.find(key);
    Require(it != memo_.end(), path_, ": malformed pickle (memo ", key, " unset)");
    return it->second;
  }
  std::vector<ValuePtr> PopToMark() {
    std::vector<ValuePtr> out;
    while (true) {
      ValuePtr v = Pop();
      if (v->kind == Value::Kind::kMark) break;
      out.push_back(v);
    }
    return {out.rbegin(), out.rend()};
  }
  const ValuePtr& Expect(const ValuePtr& v, Value::Kind kind, const char* what) const {
    Require(v->kind == kind, path_, ": malformed pickle (unexpected operand of ", what, ")");
    return v;
  }

  // ('storage', torch.<Type>Storage, key, location, numel) -> the storage in record data/<key>.
  ValuePtr PersistentLoad(const ValuePtr& id) {
    const auto& t = Expect(id, Value::Kind::kTuple, "a persistent id")->items;
    Require(t.size() == 5 && t[0]->s == "storage" && t[1]->kind == Value::Kind::kGlobal &&
                t[2]->kind == Value::Kind::kString && t[4]->kind == Value::Kind::kInt,
            path_, ": unsupported persistent id in the pickle (expected a torch storage)");
    const std::string& key = t[2]->s;
    auto& cached = storages_[key];
    if (!cached) {
      const torch::ScalarType type = StorageType(t[1]->name, path_);
      const std::string record = "data/" + key;
      Require(reader_->hasRecord(record), path_, ": storage record ", record, " is missing");
      auto [ptr, bytes] = reader_->getRecord(record);
      const int64_t numel = t[4]->i;
      const size_t need = static_cast<size_t>(numel) * torch::elementSize(type);
      Require(numel >= 0 && bytes >= need, path_, ": storage record ", record, " holds ", bytes, " bytes, ", need,
              " expected");
      cached = Make(Value::Kind::kStorage);
      cached->tensor = torch::empty({numel}, torch::TensorOptions().dtype(type));
      if (need > 0) std::memcpy(cached->tensor.data_ptr(), ptr.get(), need);
    }
    return cached;
  }

  std::vector<int64_t> Ints(const ValuePtr& v, const char* what) const {
    std::vector<int64_t> out;
    for (const auto& x : Expect(v, Value::Kind::kTuple, what)->items) {
      Require(x->kind == Value::Kind::kInt, path_, ": malformed pickle (", what, " is not integers)");
      out.push_back(x->i);
    }
    return out;
  }

  ValuePtr Reduce(const ValuePtr& fn, const std::vector<ValuePtr>& args) {
    const std::string qualified = fn->s + "." + fn->name;
    if (qualified == "collections.OrderedDict") {
      Require(args.empty(), path_, ": OrderedDict with arguments in the pickle");
      return Make(Value::Kind::kDict);
    }
    if (qualified == "torch._utils._rebuild_tensor_v2") {
      // (storage, offset, size, stride, requires_grad, backward_hooks[, metadata])
      Require(args.size() >= 4 && args[0]->kind == Value::Kind::kStorage && args[1]->kind == Value::Kind::kInt, path_,
              ": malformed _rebuild_tensor_v2 in the pickle");
      const std::vector<int64_t> size = Ints(args[2], "a tensor size"), stride = Ints(args[3], "a tensor stride");
      Require(size.size() == stride.size(), path_, ": tensor size and stride differ in length");
      int64_t last = args[1]->i;  // the highest element the view reads
      for (size_t k = 0; k < size.size(); ++k) {
        Require(size[k] >= 0 && stride[k] >= 0, path_, ": negative tensor size or stride");
        if (size[k] == 0) last = -1;
        if (last >= 0) last += (size[k] - 1) * stride[k];
      }
      Require(args[1]->i >= 0 && last < args[0]->tensor.numel(), path_, ": a tensor view exceeds its storage");
      auto v = Make(Value::Kind::kTensor);
      v->tensor = args[0]->tensor.as_strided(size, stride, args[1]->i);
      return v;
    }
    if (qualified == "torch.jit._pickle.restore_type_tag") {  // (dict or list, "Dict[str, Tensor]"): C++ writers
      Require(!args.empty(), path_, ": malformed restore_type_tag");
      return args[0];
    }
    if (qualified == "torch._utils._rebuild_parameter") {  // (data, requires_grad, backward_hooks)
      Require(!args.empty() && args[0]->kind == Value::Kind::kTensor, path_, ": malformed _rebuild_parameter");
      return args[0];
    }
    Fail(path_, ": unsupported class ", qualified, " in the pickle (expected a state dict of tensors)");
  }

  std::string path_;
  caffe2::serialize::PyTorchStreamReader* reader_;
  std::vector<uint8_t> data_;
  size_t pos_ = 0;
  std::vector<ValuePtr> stack_;
  std::map<uint64_t, ValuePtr> memo_;
  std::map<std::string, ValuePtr> storages_;
};

void Flatten(const ValuePtr& dict, const std::string& prefix, const std::string& path, SafeTensors* out) {
  for (size_t k = 0; k + 1 < dict->items.size(); k += 2) {
    const ValuePtr &key = dict->items[k], &value = dict->items[k + 1];
    Require(key->kind == Value::Kind::kString, path, ": a key of the state dict is not a string");
    const std::string name = prefix + key->s;
    if (value->kind == Value::Kind::kDict) {
      Flatten(value, name + ".", path, out);
    } else {
      Require(value->kind == Value::Kind::kTensor, path, ": '", name, "' is not a tensor");
      out->tensors[name] = FromTorch(value->tensor.contiguous());
    }
  }
}

// Refuses a zip whose central directory claims a record larger than the file can hold, before
// libtorch allocates that size (a 613-byte file claiming 4 GB; found by the fuzzer). Records are
// stored uncompressed by torch.save; a compressed one may expand at most 1032 times (deflate's
// limit). Leaves zip64 sizes and a missing directory to libtorch's own checks.
void CheckRecordSizes(const std::string& path) {
  const uint64_t file_size = std::filesystem::file_size(path);
  std::ifstream in(path, std::ios::binary);
  auto read = [&](uint64_t offset, uint64_t n) {
    std::vector<unsigned char> b(static_cast<size_t>(n));
    in.seekg(static_cast<std::streamoff>(offset));
    in.read(reinterpret_cast<char*>(b.data()), static_cast<std::streamsize>(n));
    Require(in.good(), path, ": truncated zip (cannot read its directory)");
    return b;
  };
  auto le = [](const unsigned char* p, int n) {
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | p[i];
    return v;
  };
  const uint64_t tail_size = std::min<uint64_t>(file_size, 22 + 65535);
  const std::vector<unsigned char> tail = read(file_size - tail_size, tail_size);
  int64_t eocd = -1;
  for (int64_t i = static_cast<int64_t>(tail.size()) - 22; i >= 0 && eocd < 0; --i)
    if (le(&tail[static_cast<size_t>(i)], 4) == 0x06054b50) eocd = i;
  if (eocd < 0) return;
  const uint64_t dir_size = le(&tail[static_cast<size_t>(eocd) + 12], 4);
  const uint64_t dir_offset = le(&tail[static_cast<size_t>(eocd) + 16], 4);
  if (dir_offset == 0xFFFFFFFF || dir_size == 0xFFFFFFFF) return;  // zip64
  Require(dir_offset + dir_size <= file_size, path, ": truncated or corrupt zip (its directory lies past the end)");
  const std::vector<unsigned char> dir = read(dir_offset, dir_size);
  for (size_t p = 0; p + 46 <= dir.size() && le(&dir[p], 4) == 0x02014b50;) {
    const uint64_t method = le(&dir[p + 10], 2), packed = le(&dir[p + 20], 4), size = le(&dir[p + 24], 4);
    const size_t name = static_cast<size_t>(le(&dir[p + 28], 2));
    const bool zip64 = packed == 0xFFFFFFFF || size == 0xFFFFFFFF;
    const uint64_t limit = method == 0 ? file_size : 1032 * std::min(packed, file_size) + 1024;
    Require(zip64 || size <= limit, path, ": truncated or corrupt zip (record '",
            std::string(reinterpret_cast<const char*>(&dir[p + 46]), std::min(name, dir.size() - p - 46)),
            "' claims ", size, " bytes in a file of ", file_size, ")");
    p += 46 + name + static_cast<size_t>(le(&dir[p + 30], 2)) + static_cast<size_t>(le(&dir[p + 32], 2));
  }
}

}  // namespace

SafeTensors ReadTorchCheckpoint(const std::string& path) {
  Require(std::filesystem::is_regular_file(path), path, ": no such file");
  {
    std::ifstream in(path, std::ios::binary);
    char magic[2] = {0, 0};
    in.read(magic, 2);
    Require(magic[0] == 'P' && magic[1] == 'K', path,
            ": not a zip checkpoint (a PyTorch file from before 1.6? load it with torch.load and save it again "
            "with torch.save)");
  }
  // libtorch's zip reader throws c10::Error on a corrupt archive (a bad header, a CRC that does not
  // match), when it opens the file and when it reads a record (data.pkl here, a storage in Run).
  CheckRecordSizes(path);
  ValuePtr root;
  try {
    caffe2::serialize::PyTorchStreamReader reader(path);
    Require(reader.hasRecord("data.pkl"), path, ": the zip has no data.pkl (a TorchScript archive?)");
    auto [ptr, bytes] = reader.getRecord("data.pkl");
    const auto* begin = static_cast<const uint8_t*>(ptr.get());
    Unpickler unpickler(path, &reader, std::vector<uint8_t>(begin, begin + bytes));
    root = unpickler.Run();
  } catch (const c10::Error& e) {
    Fail(path, ": not a readable PyTorch zip checkpoint (", e.what_without_backtrace(), ")");
  }
  Require(root->kind == Value::Kind::kDict, path, ": the checkpoint holds no dict of tensors");
  SafeTensors out;
  out.source = path;
  Flatten(root, "", path, &out);
  return out;
}

}  // namespace mapglue
