// Reads the tensors of a PyTorch checkpoint (`torch.save(model.state_dict(), path)`, the zip format
// PyTorch writes since 1.6) without Python. torch::pickle_load cannot: it turns every
// collections.OrderedDict (the type of every state dict) into None. Torch-free header.
#pragma once

#include <string>

#include "mapglue/core/safetensors.h"

namespace mapglue {

// The zip's data.pkl is run by a small pickle interpreter that knows what torch.save writes for a
// dict of tensors: dicts (plain or OrderedDict; the state dict's `_metadata` attribute is dropped),
// tuples, lists, strings, numbers, `torch._utils._rebuild_tensor_v2` / `_rebuild_parameter` (and
// the type tags of torch::pickle_save, which writes the same format from C++), and
// storages by persistent id (record data/<key>, shared between the tensors that view it). Nested
// dicts are flattened with '.' between the keys. Returns every tensor by name (contiguous copies,
// their own dtype); `source` is `path`. Throws Error naming the file for a missing file, a file that
// is not a zip checkpoint (e.g. the legacy pre-1.6 format: re-save it with a newer PyTorch), an
// unsupported pickle opcode or class (named), a non-tensor value (named by its key) or a storage
// record that is absent or too short.
SafeTensors ReadTorchCheckpoint(const std::string& path);

}  // namespace mapglue
