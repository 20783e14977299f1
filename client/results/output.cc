#include "client/results/output.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "absl/strings/ascii.h"
#include "fmt/format.h"

namespace mtmarl::ctl {

absl::StatusOr<Format> ParseFormat(const std::string& name) {
  const std::string lower = absl::AsciiStrToLower(name);
  if (lower == "table") return Format::kTable;
  if (lower == "json") return Format::kJson;
  if (lower == "csv") return Format::kCsv;
  return absl::InvalidArgumentError("unknown output format '" + name +
                                    "' (use table, json or csv)");
}

void Table::AddRow(std::vector<nlohmann::json> row) {
  row.resize(columns.size());
  rows.push_back(std::move(row));
}

int Table::ColumnIndex(const std::string& column) const {
  for (size_t i = 0; i < columns.size(); ++i) {
    if (columns[i] == column) return static_cast<int>(i);
  }
  return -1;
}

std::string CellText(const nlohmann::json& cell, const RenderOptions& options) {
  if (cell.is_null()) return options.null_text;
  if (cell.is_string()) return cell.get<std::string>();
  if (cell.is_boolean()) return cell.get<bool>() ? "yes" : "no";
  if (cell.is_number_integer()) return std::to_string(cell.get<int64_t>());
  if (cell.is_number_unsigned()) return std::to_string(cell.get<uint64_t>());
  if (cell.is_number_float()) {
    const double v = cell.get<double>();
    if (std::isnan(v)) return "nan";
    if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
    return fmt::format("{:.{}f}", v, options.precision);
  }
  return cell.dump();
}

namespace {

// Display width of a UTF-8 string (code points; good enough for ± and ×).
size_t DisplayWidth(const std::string& s) {
  size_t n = 0;
  for (unsigned char c : s) {
    if ((c & 0xC0) != 0x80) ++n;
  }
  return n;
}

std::string RenderText(const Table& table, const RenderOptions& options) {
  const size_t ncol = table.columns.size();
  std::vector<std::vector<std::string>> cells;
  std::vector<size_t> width(ncol, 0);
  std::vector<bool> numeric(ncol, true);
  for (size_t c = 0; c < ncol; ++c) width[c] = DisplayWidth(table.columns[c]);
  for (const auto& row : table.rows) {
    std::vector<std::string> texts(ncol);
    for (size_t c = 0; c < ncol; ++c) {
      const nlohmann::json& cell = c < row.size() ? row[c] : nlohmann::json();
      texts[c] = CellText(cell, options);
      if (!cell.is_null() && !cell.is_number()) numeric[c] = false;
      width[c] = std::max(width[c], DisplayWidth(texts[c]));
    }
    cells.push_back(std::move(texts));
  }
  std::ostringstream out;
  auto emit = [&](const std::vector<std::string>& texts) {
    std::string line;
    for (size_t c = 0; c < ncol; ++c) {
      const size_t pad = width[c] - DisplayWidth(texts[c]);
      const bool right = numeric[c] && !table.rows.empty();
      if (c > 0) line += "  ";
      if (right) line += std::string(pad, ' ');
      line += texts[c];
      if (!right && c + 1 < ncol) line += std::string(pad, ' ');
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    out << line << "\n";
  };
  emit(table.columns);
  std::vector<std::string> rule(ncol);
  for (size_t c = 0; c < ncol; ++c) rule[c] = std::string(width[c], '-');
  emit(rule);
  for (const auto& texts : cells) emit(texts);
  return out.str();
}

std::string RenderJson(const Table& table) {
  // ordered_json keeps the column order.
  std::string out = "[";
  for (size_t r = 0; r < table.rows.size(); ++r) {
    nlohmann::ordered_json object;
    for (size_t c = 0; c < table.columns.size(); ++c) {
      object[table.columns[c]] =
          c < table.rows[r].size() ? table.rows[r][c] : nlohmann::json();
    }
    out += (r == 0 ? "\n  " : ",\n  ");
    out +=
        object.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  }
  out += table.rows.empty() ? "]\n" : "\n]\n";
  return out;
}

std::string CsvCell(const nlohmann::json& cell) {
  if (cell.is_null()) return "";
  if (cell.is_string()) return CsvEscape(cell.get<std::string>());
  if (cell.is_boolean()) return cell.get<bool>() ? "true" : "false";
  if (cell.is_number_float()) {
    const double v = cell.get<double>();
    if (std::isnan(v)) return "nan";
    return fmt::format("{}", v);  // shortest round-trip representation
  }
  return CsvEscape(cell.dump());
}

std::string RenderCsv(const Table& table) {
  std::string out;
  for (size_t c = 0; c < table.columns.size(); ++c) {
    if (c > 0) out += ",";
    out += CsvEscape(table.columns[c]);
  }
  out += "\n";
  for (const auto& row : table.rows) {
    for (size_t c = 0; c < table.columns.size(); ++c) {
      if (c > 0) out += ",";
      out += CsvCell(c < row.size() ? row[c] : nlohmann::json());
    }
    out += "\n";
  }
  return out;
}

}  // namespace

std::string CsvEscape(const std::string& field) {
  if (field.find_first_of(",\"\r\n") == std::string::npos) return field;
  std::string out = "\"";
  for (char c : field) {
    if (c == '"') out += '"';
    out += c;
  }
  out += '"';
  return out;
}

std::string Render(const Table& table, Format format,
                   const RenderOptions& options) {
  switch (format) {
    case Format::kTable:
      return RenderText(table, options);
    case Format::kJson:
      return RenderJson(table);
    case Format::kCsv:
      return RenderCsv(table);
  }
  return "";
}

}  // namespace mtmarl::ctl
