#pragma once
// CSV output of the benchmarks (scripts/plot_*.py read it): one file, or
// stdout, the header line first, every row flushed as it is written (a
// benchmark stopped half way keeps the rows it finished). On close a file
// is named on stderr ("wrote PATH").

#include <cstdio>
#include <string>

#include "common/error.h"

namespace fwvr {

class CsvFile {
 public:
  // `path` "": stdout, under a "## title" line when `title` is given (one
  // stdout may carry several sections). Throws fwvr::Error when the file
  // cannot be opened.
  CsvFile(const std::string& path, const std::string& header, const std::string& title = {}) : path_(path) {
    if (path_.empty()) {
      file_ = stdout;
      if (!title.empty()) std::printf("## %s\n", title.c_str());
    } else {
      file_ = std::fopen(path_.c_str(), "w");
      require(file_ != nullptr, path_ + ": cannot open for writing");
    }
    std::fprintf(file_, "%s\n", header.c_str());
    std::fflush(file_);
  }
  ~CsvFile() {
    if (file_ != stdout) {
      std::fclose(file_);
      std::fprintf(stderr, "wrote %s\n", path_.c_str());
    }
    std::fflush(stdout);
  }
  CsvFile(const CsvFile&) = delete;
  CsvFile& operator=(const CsvFile&) = delete;

  // One row: `format` (printf, without the newline) with `values`.
  template <class... T>
  void row(const char* format, T... values) {
    std::fprintf(file_, format, values...);
    std::fputc('\n', file_);
    std::fflush(file_);
  }
  // The stream, for a row written in pieces (end it with row("")).
  std::FILE* stream() { return file_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::FILE* file_ = nullptr;
};

}  // namespace fwvr
