// File: client/results/output.h
//
// Output helper shared by every mtctl command: a Table (ordered columns, rows
// of JSON scalars) rendered as an aligned text table, a JSON array of objects
// or RFC 4180 CSV. Machine formats keep numbers unformatted (full precision)
// and column order stable; the text table rounds floats to `precision`.
// A Table is a plain value type; not thread-safe.
#ifndef MTMARL_CLIENT_RESULTS_OUTPUT_H_
#define MTMARL_CLIENT_RESULTS_OUTPUT_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::ctl {

enum class Format { kTable, kJson, kCsv };

// Parses "table" | "json" | "csv" (case-insensitive).
absl::StatusOr<Format> ParseFormat(const std::string& name);

struct Table {
  std::vector<std::string> columns;
  // Each row has columns.size() cells: null, bool, number or string.
  std::vector<std::vector<nlohmann::json>> rows;

  // Appends a row; missing trailing cells become null.
  void AddRow(std::vector<nlohmann::json> row);
  // Index of `column`, or -1.
  int ColumnIndex(const std::string& column) const;
};

struct RenderOptions {
  // Digits after the decimal point for floats in the text table (default 3).
  int precision = 3;
  // Text shown for null cells in the text table.
  std::string null_text = "-";
};

// Renders `table` in `format`. The text table ends with a newline; an empty
// table renders its header (table, csv) or "[]" (json).
std::string Render(const Table& table, Format format,
                   const RenderOptions& options = {});

// Text of one cell as the text table shows it.
std::string CellText(const nlohmann::json& cell,
                     const RenderOptions& options = {});

// One CSV field, quoted when it holds a comma, quote, CR or LF.
std::string CsvEscape(const std::string& field);

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_RESULTS_OUTPUT_H_
