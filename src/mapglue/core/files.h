// Small filesystem helpers: reading whole files and writing outputs atomically.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace mapglue {

// Reads a whole file; throws Error naming the file when it is missing or unreadable.
std::vector<char> ReadFileBytes(const std::string& path);

// Writes `path` atomically: `write` receives a temporary path in the same folder (with the same
// extension, so format-by-extension writers such as cv::imwrite work), which is renamed onto
// `path` once `write` returns. On an exception the temporary file is removed and `path` is
// untouched. Creates missing parent folders.
void WriteAtomically(const std::string& path, const std::function<void(const std::string& tmp)>& write);

// Removes the temporary files WriteAtomically(path, ...) of any process left beside `path` when it
// was killed while writing (".<stem>.tmp<pid>-<n><ext>"); `path` itself is untouched.
void RemoveStaleTemporaries(const std::string& path);

// Writes `text` to `path` atomically.
void WriteTextAtomically(const std::string& path, const std::string& text);

// The files one run writes together into a folder (match's matches.csv, matches.png, overlay.png
// and result.json), such that a reader never sees files of two runs side by side, nor a part of a
// set beside its result:
// - the constructor removes every name of the set left by an earlier run;
// - each Write is whole (the writer writes atomically: WriteAtomically, SaveImage), in the order
//   given, the last (result.json) once the others are there;
// - while the set lives, SIGINT and SIGTERM are held: one that arrives takes effect at the next
//   Write, or at Finish, after removing what the set had written, so an interrupted run leaves none
//   of its files (the process then ends by the signal, as it would have).
// One set at a time per process.
class OutputSet {
 public:
  OutputSet(const std::string& dir, std::vector<std::string> names);
  ~OutputSet();
  OutputSet(const OutputSet&) = delete;
  OutputSet& operator=(const OutputSet&) = delete;
  // dir/name; `name` must be one of the set's names.
  std::string Path(const std::string& name) const;
  // Writes `name` with `write(Path(name))`, unless a signal is pending (see above).
  void Write(const std::string& name, const std::function<void(const std::string& path)>& write);
  // All written: a signal that arrived during the last Write ends the process now (the set is whole).
  void Finish();

 private:
  void ActOnSignal();
  std::string dir_;
  std::vector<std::string> names_, written_;
  void (*old_int_)(int) = nullptr;
  void (*old_term_)(int) = nullptr;
};

}  // namespace mapglue
