// The files of a run folder: checkpoint.pt (written, read on resume, exported), model.safetensors
// and the CSV logs (rows appended; on resume, rows after the checkpoint's step dropped).
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/train/trainer_internal.h"

namespace fs = std::filesystem;

namespace mapglue {

using namespace trainer_internal;

namespace {

// Reads checkpoint.pt (`path`) into `ar`; a missing file, or one libtorch cannot read (truncated,
// not a checkpoint), is an Error naming it.
void LoadArchive(const std::string& path, torch::serialize::InputArchive* ar, const torch::Device& device) {
  Require(fs::is_regular_file(path), "train: no checkpoint ", path, " to resume from");
  try {
    ar->load_from(path, device);
  } catch (const c10::Error&) {
    Fail(path, ": truncated or corrupt checkpoint (not a checkpoint.pt that mapglue train wrote)");
  }
}

// Reads `key` of a loaded checkpoint into `module` (or the optimiser): a missing or mis-shaped entry
// is an Error naming the file.
template <class Loadable>
void LoadEntry(torch::serialize::InputArchive& ar, const char* key, Loadable& target, const std::string& path) {
  try {
    torch::serialize::InputArchive part;
    ar.read(key, part);
    target.load(part);
  } catch (const c10::Error&) {
    Fail(path, ": truncated or corrupt checkpoint (its '", key, "' does not load into this run's configuration)");
  }
}

int64_t LoadStep(torch::serialize::InputArchive& ar, const std::string& path) {
  try {
    torch::Tensor s;
    ar.read("step", s);
    return s.item<int64_t>();
  } catch (const c10::Error&) {
    Fail(path, ": truncated or corrupt checkpoint (no step)");
  }
}

}  // namespace

namespace trainer_internal {

void TruncateCsv(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string line, out;
  bool header = true;
  while (std::getline(in, line)) {
    if (header || (!line.empty() && std::stoll(line.substr(0, line.find(','))) <= step)) out += line + "\n";
    header = false;
  }
  in.close();
  WriteTextAtomically(path, out);
}

void AppendLine(const std::string& path, const std::string& header, const std::string& line) {
  const bool fresh = !fs::exists(path);
  std::ofstream out(path, std::ios::app);
  Require(static_cast<bool>(out), "train: cannot write ", path);
  if (fresh) out << header << "\n";
  out << line << "\n";
}

void ExportNets(const SuperPointNetImpl& sp, const MapGlueNetImpl& matcher, const FineNetImpl* fine,
                const ModelConfig& model, const std::string& path, bool half, const std::string& note) {
  SafeTensors file;
  SaveStateDict(sp, &file, "superpoint.", half);
  SaveStateDict(matcher, &file, "matcher.", half);
  if (fine) SaveStateDict(*fine, &file, "fine.", half);
  file.metadata["mapglue_config"] = model.ToJson().dump();
  file.metadata["note"] = note;
  WriteSafetensors(path, file);
}

}  // namespace trainer_internal

void Trainer::Impl::LoadCheckpoint(const std::string& path) {
  torch::serialize::InputArchive ar;
  LoadArchive(path, &ar, device);
  LoadEntry(ar, "superpoint", *sp, path);
  LoadEntry(ar, "matcher", *matcher, path);
  LoadEntry(ar, "optimizer", *adam, path);
  // A run that gained the head after its checkpoint (init_weights replaced by a model with one)
  // keeps the loaded head.
  torch::serialize::InputArchive part;
  if (with_fine && ar.try_read("fine", part)) fine->load(part);
  step = LoadStep(ar, path);
  saved_step = step;
}

void Trainer::SaveCheckpoint() {
  Impl& t = *impl_;
  torch::serialize::OutputArchive ar, a_sp, a_m, a_opt;
  t.sp->save(a_sp);
  t.matcher->save(a_m);
  t.adam->save(a_opt);
  ar.write("superpoint", a_sp);
  ar.write("matcher", a_m);
  ar.write("optimizer", a_opt);
  if (t.with_fine) {
    torch::serialize::OutputArchive a_fine;
    t.fine->save(a_fine);
    ar.write("fine", a_fine);
  }
  ar.write("step", torch::tensor(t.step, torch::kLong));
  WriteAtomically(t.Path("checkpoint.pt"), [&](const std::string& tmp) { ar.save_to(tmp); });
  ExportNets(*t.sp, *t.matcher, t.ExportedFine(), t.config.model, t.Path("model.safetensors"), t.config.export_half,
             "trained by mapglue train, step " + std::to_string(t.step));
  t.saved_step = t.step;
}

void ExportCheckpoint(const std::string& run_dir, const std::string& model_path, bool half) {
  const TrainConfig config = ReadRunConfig(run_dir);
  SuperPointNet sp;
  MapGlueNet matcher(config.model.matcher);
  const std::string path = (fs::path(run_dir) / "checkpoint.pt").string();
  torch::serialize::InputArchive ar;
  LoadArchive(path, &ar, torch::kCPU);
  LoadEntry(ar, "superpoint", *sp, path);
  LoadEntry(ar, "matcher", *matcher, path);
  FineNet fine(config.model.fine_centred);
  torch::serialize::InputArchive part;
  const bool with_fine = ar.try_read("fine", part);
  if (with_fine) fine->load(part);
  ExportNets(*sp, *matcher, with_fine ? fine.get() : nullptr, config.model, model_path, half,
             "trained by mapglue train, step " + std::to_string(LoadStep(ar, path)));
}

}  // namespace mapglue
