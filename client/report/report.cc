#include "client/report/report.h"

#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/results/stats.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"

namespace mtmarl::report {
namespace {

// Sweep axis names as the coordinator stores them in EvalRow::params.
constexpr char kTrainTasksAxis[] = "train_tasks";
constexpr char kRolloutsAxis[] = "dataset.rollouts";
constexpr char kEmbedAxis[] = "model.embed_dim";
constexpr char kQualityAxis[] = "dataset.quality";

std::optional<double> NumericParam(const ctl::EvalRow& row,
                                   const std::string& axis) {
  auto it = row.params.find(axis);
  if (it == row.params.end()) return std::nullopt;
  if (it->second.is_number()) return it->second.get<double>();
  if (it->second.is_array()) return static_cast<double>(it->second.size());
  return std::nullopt;
}

// Per seed: mean over tasks. Across seeds: mean, std and stderr.
SeedStat StatOverSeeds(const std::vector<const ctl::EvalRow*>& rows) {
  std::map<long long, std::pair<double, int>> per_seed;
  SeedStat stat;
  for (const auto* row : rows) {
    auto& [sum, count] = per_seed[row->seed];
    sum += row->normalized;
    ++count;
    stat.episodes = std::max<long long>(stat.episodes, row->episodes);
  }
  std::vector<double> values;
  for (const auto& [seed, sc] : per_seed)
    values.push_back(sc.first / sc.second);
  const ctl::Summary summary = ctl::Summarize(values);
  stat.n = summary.n;
  stat.mean = summary.mean;
  // One seed has no spread to show: plot it without a band.
  stat.std_ = summary.n > 1 ? summary.std : 0.0;
  stat.stderr_ = summary.n > 1 ? summary.stderr_ : 0.0;
  return stat;
}

std::string Fmt(double v, int digits = 3) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

std::string NoteOf(const std::vector<Series>& series) {
  int n_min = 1 << 30, n_max = 0;
  long long episodes = 0;
  for (const auto& s : series) {
    for (const auto& [x, st] : s.points) {
      n_min = std::min(n_min, st.n), n_max = std::max(n_max, st.n);
      episodes = std::max(episodes, st.episodes);
    }
  }
  if (n_max == 0) return "no data";
  const std::string n =
      n_min == n_max ? absl::StrCat(n_max) : absl::StrCat(n_min, "-", n_max);
  return absl::StrCat("n = ", n, " seeds, ", episodes, " episodes per task");
}

absl::Status RunGnuplot(const std::string& gnuplot,
                        const std::string& script_path) {
  const std::string command =
      absl::StrCat(gnuplot, " '", script_path, "' 2>&1");
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr)
    return absl::InternalError(absl::StrCat("cannot run ", gnuplot));
  std::string output;
  char buf[512];
  while (fgets(buf, sizeof(buf), pipe) != nullptr) output += buf;
  const int rc = pclose(pipe);
  if (rc != 0) {
    return absl::InternalError(absl::StrCat("gnuplot failed on ", script_path,
                                            " (exit ", WEXITSTATUS(rc),
                                            "): ", output));
  }
  return absl::OkStatus();
}

// Writes `<name>.dat` + `<name>.gp` and renders `<name>.png` and `<name>.svg`.
absl::Status Plot(const ReportConfig& config, const std::string& name,
                  const std::string& data, const std::string& body,
                  ReportFiles* files) {
  const std::string base = config.out_dir + "/" + name;
  RETURN_IF_ERROR(WriteFileAtomic(base + ".dat", data));
  for (const char* terminal : {"png", "svg"}) {
    std::ostringstream gp;
    if (std::string(terminal) == "png") {
      gp << "set terminal pngcairo size 1200,500 font 'sans,10'\n";
    } else {
      gp << "set terminal svg size 1200,500 font 'sans,10' dynamic\n";
    }
    gp << "set output '" << base << "." << terminal << "'\n";
    gp << "datafile = '" << base << ".dat'\n";
    gp << "set key outside right\nset grid\n" << body;
    const std::string script = base + "." + terminal + ".gp";
    RETURN_IF_ERROR(WriteFileAtomic(script, gp.str()));
    RETURN_IF_ERROR(RunGnuplot(config.gnuplot, script));
    std::remove(script.c_str());
    files->files.push_back(name + "." + terminal);
  }
  return absl::OkStatus();
}

// Line plot with std bands (column 3 of SeriesData), one panel per split (train
// | test) as in the paper's figures; series are data-file indices (blank-line
// pairs).
std::string LinePlotBody(const std::vector<Series>& series,
                         const std::string& xlabel, const std::string& title,
                         bool logx) {
  std::set<std::string, std::greater<>> splits;  // "train" panel first
  std::map<std::string, int> color;  // one colour per algorithm across panels
  for (const auto& s : series) {
    splits.insert(s.split);
    color.emplace(s.algo, static_cast<int>(color.size()) + 1);
  }
  std::ostringstream gp;
  gp << "set ylabel 'normalised return'\nset xlabel '" << xlabel << "'\n";
  gp << (logx ? "set logscale x 2\n" : "set xtics 1\n");
  gp << "set style fill transparent solid 0.2 noborder\n";
  gp << "set multiplot layout 1," << splits.size() << " title '" << title
     << "'\n";
  for (const auto& split : splits) {
    gp << "set title '" << split << " tasks'\nplot ";
    bool first = true;
    for (size_t i = 0; i < series.size(); ++i) {
      const auto& s = series[i];
      if (s.split != split) continue;
      if (!first) gp << ", ";
      first = false;
      gp << "datafile index " << i
         << " using 1:($2-$3):($2+$3) with filledcurves lc " << color[s.algo]
         << " notitle, datafile index " << i
         << " using 1:2 with linespoints lw 2 pt 7 lc " << color[s.algo]
         << " title '" << s.algo << "'";
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  return gp.str();
}

std::string SeriesData(const std::vector<Series>& series) {
  std::ostringstream data;
  for (const auto& s : series) {
    data << "# " << s.env << " " << s.algo << " " << s.split << "\n";
    for (const auto& [x, st] : s.points) {
      data << x << " " << st.mean << " " << st.std_ << " " << st.n << "\n";
    }
    data << "\n\n";
  }
  return data.str();
}

nlohmann::json SeriesJson(const std::vector<Series>& series) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& s : series) {
    nlohmann::json points = nlohmann::json::array();
    for (const auto& [x, st] : s.points) {
      points.push_back({{"x", x},
                        {"mean", st.mean},
                        {"std", st.std_},
                        {"stderr", st.stderr_},
                        {"n", st.n},
                        {"episodes", st.episodes}});
    }
    out.push_back({{"env", s.env},
                   {"algo", s.algo},
                   {"split", s.split},
                   {"points", points}});
  }
  return out;
}

std::vector<Series> SeriesOfEnv(const std::vector<Series>& all,
                                const std::string& env) {
  std::vector<Series> out;
  for (const auto& s : all) {
    if (s.env == env) out.push_back(s);
  }
  return out;
}

std::set<std::string> EnvsOf(const std::vector<ctl::EvalRow>& rows) {
  std::set<std::string> envs;
  for (const auto& row : rows) envs.insert(row.env);
  return envs;
}

}  // namespace

std::vector<Series> AggregateByAxis(const std::vector<ctl::EvalRow>& rows,
                                    const std::string& axis) {
  std::map<std::tuple<std::string, std::string, std::string>,
           std::map<double, std::vector<const ctl::EvalRow*>>>
      groups;
  for (const auto& row : rows) {
    const auto x = NumericParam(row, axis);
    if (!x) continue;
    groups[{row.env, row.algo, row.split}][*x].push_back(&row);
  }
  std::vector<Series> out;
  for (const auto& [key, by_x] : groups) {
    Series s;
    std::tie(s.env, s.algo, s.split) = key;
    for (const auto& [x, members] : by_x) s.points[x] = StatOverSeeds(members);
    out.push_back(std::move(s));
  }
  return out;
}

std::vector<StMtRatio> StMtRatios(const std::vector<ctl::EvalRow>& rows) {
  const auto diversity = AggregateByAxis(rows, kTrainTasksAxis);
  std::vector<StMtRatio> out;
  for (const auto& env : EnvsOf(rows)) {
    StMtRatio r;
    r.env = env;
    r.n_min = 1 << 30;
    double sum = 0, best_sum = 0;
    // Variance components of the averaged ratio, each with its seeds - 1.
    std::vector<std::pair<double, int>> components;
    for (const auto& s : SeriesOfEnv(diversity, env)) {
      if (s.split != "test") continue;
      auto st_it = s.points.find(1.0);
      if (st_it == s.points.end() || s.points.rbegin()->first < 2) continue;
      const SeedStat& st = st_it->second;
      if (st.mean <= 0) continue;
      const auto& [k_max, mt] = *s.points.rbegin();
      const double ratio = mt.mean / st.mean;
      double best = -1e300;
      for (const auto& [k, p] : s.points)
        if (k >= 2) best = std::max(best, p.mean / st.mean);
      sum += ratio, best_sum += best, ++r.algos;
      r.largest_k = std::max(r.largest_k, k_max);
      for (const SeedStat* p : {&st, &mt}) {
        r.n_min = std::min(r.n_min, p->n), r.n_max = std::max(r.n_max, p->n);
        r.episodes = std::max(r.episodes, p->episodes);
      }
      // Delta method: var(r) ~ se_mt^2 / st^2 + r^2 se_st^2 / st^2, written
      // so that a zero MT mean still contributes its spread.
      components.push_back(
          {mt.stderr_ * mt.stderr_ / (st.mean * st.mean), mt.n - 1});
      components.push_back(
          {ratio * ratio * st.stderr_ * st.stderr_ / (st.mean * st.mean),
           st.n - 1});
    }
    if (r.algos == 0) continue;
    r.headline = sum / r.algos;
    r.best_k = best_sum / r.algos;
    double var = 0, denom = 0;
    bool defined = true;
    for (auto& [c, dof] : components) {
      c /= static_cast<double>(r.algos) * r.algos;
      var += c;
      if (dof < 1)
        defined = false;
      else
        denom += c * c / dof;
    }
    if (!defined) {
      r.ci95_low = r.ci95_high = std::nan("");
    } else if (var == 0) {
      r.ci95_low = r.ci95_high = r.headline;
    } else {
      const double df = var * var / denom;
      const double half = ctl::StudentTQuantile(0.975, df) * std::sqrt(var);
      r.ci95_low = r.headline - half, r.ci95_high = r.headline + half;
    }
    out.push_back(r);
  }
  return out;
}

std::string StMtReading(const StMtRatio& r) {
  const bool has_ci = !std::isnan(r.ci95_low) && !std::isnan(r.ci95_high);
  std::string seeds = r.n_min == r.n_max ? absl::StrCat(r.n_min)
                                         : absl::StrCat(r.n_min, "-", r.n_max);
  std::string line = absl::StrCat(
      r.env, ": multi-task / single-task on held-out test tasks = ",
      absl::StrFormat("%.2f", r.headline), " at k = ", r.largest_k, " (",
      has_ci ? absl::StrFormat("95%% CI %.2f-%.2f", r.ci95_low, r.ci95_high)
             : std::string("no CI: fewer than 2 seeds"),
      absl::StrFormat("; best k >= 2: %.2f), ", r.best_k), r.algos,
      r.algos == 1 ? " algorithm, " : " algorithms, ", seeds,
      r.n_max == 1 ? " seed, " : " seeds, ", r.episodes,
      " episodes per task: ");
  const char* side = r.headline > 1   ? "above 1"
                     : r.headline < 1 ? "below 1"
                                      : "equal to 1";
  if (!has_ci) {
    absl::StrAppend(&line, side, ", significance unknown");
  } else if (r.ci95_low > 1 || r.ci95_high < 1) {
    absl::StrAppend(&line, side,
                    ", significant at this scale (the CI "
                    "excludes 1)");
  } else {
    absl::StrAppend(&line, side,
                    ", not significant at this scale (the CI "
                    "contains 1)");
  }
  return line;
}

AggregateTable MakeAggregateTable(const std::vector<ctl::EvalRow>& rows) {
  AggregateTable table;
  // Test rows only; where a task-diversity axis exists, its largest value.
  std::map<std::string, double> max_tasks;
  for (const auto& row : rows) {
    if (row.split != "test") continue;
    if (auto n = NumericParam(row, kTrainTasksAxis)) {
      max_tasks[row.env] = std::max(max_tasks[row.env], *n);
    }
  }
  std::map<std::string, std::map<std::string, std::vector<const ctl::EvalRow*>>>
      cells;
  std::set<std::string> envs, algos;
  for (const auto& row : rows) {
    if (row.split != "test") continue;
    auto it = max_tasks.find(row.env);
    if (it != max_tasks.end() &&
        NumericParam(row, kTrainTasksAxis) != it->second)
      continue;
    cells[row.algo][row.env].push_back(&row);
    envs.insert(row.env);
    algos.insert(row.algo);
  }
  table.envs.assign(envs.begin(), envs.end());
  table.envs.push_back("combined");
  table.algos.assign(algos.begin(), algos.end());
  int seeds_min = 1 << 30, seeds_max = 0;
  long long episodes = 0;
  for (const auto& algo : table.algos) {
    double sum = 0, var = 0;
    int k = 0, n_min = 1 << 30;
    for (const auto& env : envs) {
      auto it = cells[algo].find(env);
      if (it == cells[algo].end()) continue;
      const SeedStat st = StatOverSeeds(it->second);
      table.value[algo][env] = st;
      sum += st.mean, var += st.stderr_ * st.stderr_, ++k;
      n_min = std::min(n_min, st.n);
      seeds_min = std::min(seeds_min, st.n);
      seeds_max = std::max(seeds_max, st.n);
      episodes = std::max(episodes, st.episodes);
    }
    if (k == static_cast<int>(envs.size()) && k > 0) {
      SeedStat combined;
      combined.n = n_min;
      combined.mean = sum / k;
      combined.stderr_ = std::sqrt(var) / k;
      table.value[algo]["combined"] = combined;
    }
  }
  table.note = seeds_max == 0
                   ? std::string("no data")
                   : absl::StrCat("n = ",
                                  seeds_min == seeds_max
                                      ? absl::StrCat(seeds_max)
                                      : absl::StrCat(seeds_min, "-", seeds_max),
                                  " seeds, ", episodes, " episodes per task");
  // Best (highest mean) per column in bold.
  std::map<std::string, std::string> best;
  for (const auto& env : table.envs) {
    double top = -1e300;
    for (const auto& algo : table.algos) {
      auto it = table.value[algo].find(env);
      if (it != table.value[algo].end() && it->second.mean > top) {
        top = it->second.mean, best[env] = algo;
      }
    }
  }
  std::ostringstream md, tex;
  md << "| algorithm | " << absl::StrJoin(table.envs, " | ") << " |\n|---|";
  for (size_t i = 0; i < table.envs.size(); ++i) md << "---|";
  md << "\n";
  tex << "\\begin{tabular}{l" << std::string(table.envs.size(), 'c')
      << "}\n\\toprule\n"
      << "Algorithm & " << absl::StrJoin(table.envs, " & ")
      << " \\\\\n\\midrule\n";
  for (const auto& algo : table.algos) {
    md << "| " << algo << " |";
    tex << algo;
    for (const auto& env : table.envs) {
      auto it = table.value[algo].find(env);
      if (it == table.value[algo].end()) {
        md << " – |";
        tex << " & --";
        continue;
      }
      const std::string cell =
          Fmt(it->second.mean) + " ± " + Fmt(it->second.stderr_);
      const std::string tex_cell =
          Fmt(it->second.mean) + " $\\pm$ " + Fmt(it->second.stderr_);
      const bool bold = best[env] == algo;
      md << " " << (bold ? "**" + cell + "**" : cell) << " |";
      tex << " & " << (bold ? "\\textbf{" + tex_cell + "}" : tex_cell);
    }
    md << "\n";
    tex << " \\\\\n";
  }
  tex << "\\bottomrule\n\\end{tabular}\n";
  md << "\nTest tasks, normalised return (mean ± stderr over seeds; per seed "
        "the mean over the "
        "test tasks), at the largest number of training tasks of each env; "
     << table.note << ".\n";
  table.markdown = md.str();
  table.latex = tex.str();
  return table;
}

std::string ProvenanceLine(const std::vector<ctl::EvalRow>& rows) {
  // Short commit (+ "-dirty") -> (rows, "build type, compiler").
  std::map<std::string, std::pair<int, std::string>> by_commit;
  for (const auto& r : rows) {
    const std::string full = r.provenance.value("commit", "");
    const std::string commit =
        full.empty() || full == "unknown"
            ? "unknown"
            : full.substr(0, 12) +
                  (r.provenance.value("dirty", false) ? "-dirty" : "");
    auto& [n, build] = by_commit[commit];
    ++n;
    if (build.empty() && r.provenance.contains("build_type")) {
      build = absl::StrCat(r.provenance.value("build_type", ""), ", ",
                           r.provenance.value("compiler", ""));
    }
  }
  std::vector<std::string> parts;
  for (const auto& [commit, info] : by_commit) {
    parts.push_back(absl::StrCat("commit ", commit, " (", info.first, " rows)",
                                 info.second.empty() ? "" : ", ", info.second));
  }
  return absl::StrCat("code: ", absl::StrJoin(parts, "; "),
                      by_commit.size() > 1 ? "; MIXED COMMITS" : "");
}

absl::StatusOr<ReportFiles> WriteReport(const std::vector<ctl::EvalRow>& rows,
                                        const ReportConfig& config) {
  if (rows.empty())
    return absl::InvalidArgumentError("no result rows to report on");
  if (config.out_dir.empty())
    return absl::InvalidArgumentError("--out directory is empty");
  RETURN_IF_ERROR(MakeDirs(config.out_dir));
  ReportFiles files;
  nlohmann::json summary;
  std::vector<std::pair<std::string, std::string>>
      figures;  // (file base, caption)

  // 1. Task diversity per env.
  const auto diversity = AggregateByAxis(rows, kTrainTasksAxis);
  for (const auto& env : EnvsOf(rows)) {
    auto series = SeriesOfEnv(diversity, env);
    if (series.empty()) continue;
    std::sort(series.begin(), series.end(),
              [](const Series& a, const Series& b) {
                return std::tie(a.split, a.algo) < std::tie(b.split, b.algo);
              });
    const std::string note = NoteOf(series);
    const std::string name = "task_diversity_" + env;
    RETURN_IF_ERROR(
        Plot(config, name, SeriesData(series),
             LinePlotBody(series, "number of training tasks",
                          env + ": task diversity (" + note + ")", false),
             &files));
    summary["task_diversity"][env] = SeriesJson(series);
    figures.push_back(
        {name, env +
                   ": normalised return vs training tasks, mean ± std over "
                   "seeds; " +
                   note});
  }

  // 2. ST -> MT ratio on test tasks, averaged over algorithms: headline at
  // the largest k with its CI; best k >= 2 as a second, labelled bar.
  const std::vector<StMtRatio> ratio_stats = StMtRatios(rows);
  if (!ratio_stats.empty()) {
    std::ostringstream ratio_data;
    nlohmann::json ratios = nlohmann::json::object();
    int n_min = 1 << 30, n_max = 0;
    long long episodes = 0;
    std::string largest_k;
    for (size_t i = 0; i < ratio_stats.size(); ++i) {
      const StMtRatio& r = ratio_stats[i];
      // CI bounds as 0-width when undefined so gnuplot still draws the bar.
      const bool has_ci = !std::isnan(r.ci95_low);
      ratio_data << i << " \"" << r.env << " (k=" << r.largest_k << ")\" "
                 << r.headline << " " << (has_ci ? r.ci95_low : r.headline)
                 << " " << (has_ci ? r.ci95_high : r.headline) << " "
                 << r.best_k << "\n";
      nlohmann::json j = {{"headline", r.headline}, {"largest_k", r.largest_k},
                          {"best_k", r.best_k},     {"algos", r.algos},
                          {"seeds_min", r.n_min},   {"seeds_max", r.n_max},
                          {"episodes", r.episodes}};
      j["ci95_low"] = has_ci ? nlohmann::json(r.ci95_low) : nlohmann::json();
      j["ci95_high"] = has_ci ? nlohmann::json(r.ci95_high) : nlohmann::json();
      ratios[r.env] = j;
      n_min = std::min(n_min, r.n_min), n_max = std::max(n_max, r.n_max);
      episodes = std::max(episodes, r.episodes);
    }
    const std::string note = absl::StrCat(
        "n = ",
        n_min == n_max ? absl::StrCat(n_max) : absl::StrCat(n_min, "-", n_max),
        " seeds, ", episodes, " episodes per task");
    RETURN_IF_ERROR(Plot(
        config, "st_mt_ratio", ratio_data.str(),
        "set title 'MT / ST on test tasks: mean at the largest k / mean at "
        "k = 1, 95% CI; best k >= 2 beside it; averaged over algorithms (" +
            note +
            ")'\nset ylabel 'ratio'\nset style fill solid 0.6\n"
            "set boxwidth 0.35 absolute\nset yrange [0:*]\n" +
            absl::StrCat("set xrange [-0.6:", ratio_stats.size() - 0.4, "]\n") +
            // Ratio 1 (MT = ST) as a dashed reference line.
            "set arrow from graph 0, first 1 to graph 1, first 1 nohead dt 2\n"
            "plot datafile using ($1-0.2):3:xtic(2) with boxes "
            "title 'largest k (headline)', '' using ($1-0.2):3:4:5 with "
            "yerrorbars pt 0 lc black title '95% CI', '' using "
            "($1-0.2):3:(sprintf('%.2fx', $3)) with labels offset 0,1 "
            "notitle, '' using ($1+0.2):6 with boxes title 'best k >= 2', "
            "'' using ($1+0.2):6:(sprintf('%.2fx', $6)) with labels offset "
            "0,1 notitle\n",
        &files));
    summary["st_mt_ratio"] = ratios;
    figures.push_back(
        {"st_mt_ratio",
         "ST→MT ratio on held-out tasks per env: mean at the largest k / mean "
         "at k = 1 with 95% CI (headline); best k ≥ 2 beside it, labelled; " +
             note});
  }

  // 3. Dataset size, model size, quality.
  struct AxisFigure {
    const char* axis;
    const char* name;
    const char* xlabel;
    bool logx;
  };
  for (const AxisFigure& f :
       {AxisFigure{kRolloutsAxis, "dataset_size", "rollouts", false},
        AxisFigure{kEmbedAxis, "model_size", "embedding dim", true}}) {
    const auto series = AggregateByAxis(rows, f.axis);
    bool varies = false;
    for (const auto& s : series) varies |= s.points.size() > 1;
    if (!varies) continue;
    RETURN_IF_ERROR(Plot(
        config, f.name, SeriesData(series),
        LinePlotBody(series, f.xlabel,
                     std::string(f.name) + " scaling (" + NoteOf(series) + ")",
                     f.logx),
        &files));
    summary[f.name] = SeriesJson(series);
    figures.push_back({f.name, std::string(f.name) +
                                   " scaling, mean ± std over seeds; " +
                                   NoteOf(series)});
  }
  {
    // Quality subsets are categorical: bars per (quality, algo, split).
    std::map<std::tuple<std::string, std::string, std::string>,
             std::vector<const ctl::EvalRow*>>
        groups;
    for (const auto& row : rows) {
      auto it = row.params.find(kQualityAxis);
      if (it == row.params.end() || !it->second.is_string()) continue;
      groups[{it->second.get<std::string>(), row.algo, row.split}].push_back(
          &row);
    }
    std::set<std::string> qualities;
    for (const auto& [key, members] : groups)
      qualities.insert(std::get<0>(key));
    if (qualities.size() > 1) {
      std::ostringstream data;
      nlohmann::json q = nlohmann::json::array();
      int i = 0;
      int n_max = 0;
      long long episodes = 0;
      for (const auto& [key, members] : groups) {
        const SeedStat st = StatOverSeeds(members);
        n_max = std::max(n_max, st.n),
        episodes = std::max(episodes, st.episodes);
        const std::string label =
            std::get<0>(key) + "/" + std::get<1>(key) + "/" + std::get<2>(key);
        data << i++ << " \"" << label << "\" " << st.mean << " " << st.std_
             << "\n";
        q.push_back({{"quality", std::get<0>(key)},
                     {"algo", std::get<1>(key)},
                     {"split", std::get<2>(key)},
                     {"mean", st.mean},
                     {"std", st.std_},
                     {"stderr", st.stderr_},
                     {"n", st.n}});
      }
      RETURN_IF_ERROR(
          Plot(config, "quality", data.str(),
               absl::StrCat("set title 'dataset quality ablation (n <= ", n_max,
                            " seeds, ", episodes,
                            " episodes per task)'\nset ylabel 'normalised "
                            "return'\nset style fill "
                            "solid 0.6\nset boxwidth 0.6\nset xtics rotate by "
                            "-30\nset yrange [0:*]\n"
                            "plot datafile using 1:3:xtic(2) with boxes "
                            "notitle, '' using 1:3:4 with "
                            "yerrorbars pt 0 lc black notitle\n"),
               &files));
      summary["quality"] = q;
      figures.push_back(
          {"quality",
           absl::StrCat("dataset quality ablation (mean ± std; n "
                        "<= ",
                        n_max, " seeds, ", episodes, " episodes per task)")});
    }
  }

  // 4. Proxy coverage curves.
  for (const auto& [env, curve] : config.coverage) {
    if (curve.empty()) continue;
    std::ostringstream data;
    for (const auto& p : curve)
      data << p.num_train_tasks << " " << p.normalized << "\n";
    RETURN_IF_ERROR(Plot(
        config, "coverage_" + env, data.str(),
        "set title '" + env +
            ": proxy coverage of the test set (normalised by "
            "N = 1)'\nset xlabel 'number of training tasks'\nset ylabel 'PC / "
            "PC(1)'\n"
            "plot datafile using 1:2 with linespoints lw 2 pt 7 title 'PC'\n",
        &files));
    figures.push_back({"coverage_" + env, env + ": proxy coverage vs N"});
  }

  // 5. Tables, summary, index.
  const AggregateTable table = MakeAggregateTable(rows);
  const std::string provenance = ProvenanceLine(rows);
  summary["provenance"] = provenance;
  RETURN_IF_ERROR(WriteFileAtomic(config.out_dir + "/table.md",
                                  table.markdown + "\n" + provenance + "\n"));
  RETURN_IF_ERROR(WriteFileAtomic(config.out_dir + "/table.tex", table.latex));
  files.files.push_back("table.md");
  files.files.push_back("table.tex");
  for (const auto& algo : table.algos) {
    for (const auto& [env, st] : table.value.at(algo)) {
      summary["table"][algo][env] = {
          {"mean", st.mean}, {"stderr", st.stderr_}, {"n", st.n}};
    }
  }
  RETURN_IF_ERROR(
      WriteFileAtomic(config.out_dir + "/summary.json", summary.dump(2)));
  files.files.push_back("summary.json");

  std::ostringstream html;
  html << "<!doctype html><html><head><meta charset='utf-8'><title>"
       << config.title
       << "</"
          "title><style>body{font-family:sans-serif;max-width:1250px;margin:"
          "auto}"
          "table{border-collapse:collapse}td,th{border:1px solid "
          "#ccc;padding:4px 8px}"
          "</style></head><body><h1>"
       << config.title
       << "</h1><h2>Aggregate (test tasks)</h2><table><tr><th>algorithm</th>";
  for (const auto& env : table.envs) html << "<th>" << env << "</th>";
  html << "</tr>";
  for (const auto& algo : table.algos) {
    html << "<tr><td>" << algo << "</td>";
    for (const auto& env : table.envs) {
      auto it = table.value.at(algo).find(env);
      html << "<td>"
           << (it == table.value.at(algo).end()
                   ? std::string("–")
                   : Fmt(it->second.mean) + " ± " + Fmt(it->second.stderr_) +
                         " (n=" + std::to_string(it->second.n) + ")")
           << "</td>";
    }
    html << "</tr>";
  }
  html << "</table><p>mean ± stderr over seeds (as the paper's aggregate "
          "table); "
       << table.note << "; figures show mean ± std</p><p class='provenance'>"
       << provenance << "</p>";
  if (!ratio_stats.empty()) {
    html << "<h2>ST→MT ratio (test tasks)</h2><ul>";
    for (const StMtRatio& r : ratio_stats) {
      html << "<li>" << r.env << ": headline (largest k = " << r.largest_k
           << ") " << Fmt(r.headline, 2) << "×, 95% CI "
           << (std::isnan(r.ci95_low) ? std::string("n/a (one seed)")
                                      : "[" + Fmt(r.ci95_low, 2) + ", " +
                                            Fmt(r.ci95_high, 2) + "]")
           << "; best k ≥ 2: " << Fmt(r.best_k, 2) << "× (" << r.algos
           << " algorithms, n = " << r.n_min
           << (r.n_min == r.n_max ? "" : "-" + std::to_string(r.n_max))
           << " seeds, " << r.episodes << " episodes per task)</li>";
    }
    html << "</ul><p class='provenance'>" << provenance << "</p>";
  }
  for (const auto& [name, caption] : figures) {
    html << "<h2>" << caption << "</h2><img src='" << name
         << ".svg' width='100%'><p class='provenance'>" << provenance << "</p>";
  }
  html << "</body></html>\n";
  RETURN_IF_ERROR(WriteFileAtomic(config.out_dir + "/index.html", html.str()));
  files.files.push_back("index.html");
  return files;
}

}  // namespace mtmarl::report
