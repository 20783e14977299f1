// mtdata: offline dataset tool (docs/datasets.md).
//
//   mtdata collect TASK --rollouts R --seed S --out DIR [--episodes-per-rollout
//   128]
//                       [--threads K] [--quality-exponent 1]
//                       [--reference-episodes 320]
//                       [--compressor zstd|none] [--level 3] [--restart]
//                       [--quiet]
//   mtdata stats DIR [--format table|json]
//   mtdata verify DIR
//   mtdata sample DIR... [--batch-size 480] [--seq-len 20] [--quality
//   all|low|high]
//                        [--max-rollouts L] [--seed S] [--batches 1]
//   mtdata import-vault PATH --env E --task T --out DIR [--compressor
//   zstd|none]
//                       [--level 3] [--reference-episodes 320] [--threads 1]
//                       [--allow-missing-chunks]
//   mtdata export-vault DIR --out VAULT_UID_DIR [--numbered-manifest]
//                       [--uncompressed-nodes]
//
// Exit status: 0 on success, 1 on a runtime error (message on stderr), 2 on
// bad usage.
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/str_cat.h"
#include "common/provenance.h"
#include "worker/data/collect.h"
#include "worker/data/dataset.h"
#include "worker/data/sampler.h"
#include "worker/data/stats.h"
#include "worker/data/vault/vault.h"

namespace {

int Fail(const absl::Status& status) {
  std::cerr << "mtdata: " << status << "\n";
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mtmarl::data;
  CLI::App app{
      "mtdata: collect, inspect and sample offline multi-agent datasets"};
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mtdata"); });
  app.require_subcommand(1);

  CollectConfig collect;
  std::string compressor = "zstd";
  bool restart = false, quiet = false;
  CLI::App* c = app.add_subcommand("collect", "collect a dataset for one task");
  c->add_option("task", collect.task, "task name, e.g. lbf/8x8-2p-2f")
      ->required();
  c->add_option("--rollouts", collect.rollouts, "rollouts (evaluations) R")
      ->required();
  c->add_option("--seed", collect.seed, "master seed")->required();
  c->add_option("--out", collect.out_dir, "dataset directory to create")
      ->required();
  c->add_option("--episodes-per-rollout", collect.episodes_per_rollout,
                "episodes per rollout (one evaluation)")
      ->capture_default_str();
  c->add_option("--steps-per-rollout", collect.steps_per_rollout,
                "timestep budget per rollout: play waves of "
                "--episodes-per-rollout episodes until this many steps are "
                "recorded (0 = off: exactly --episodes-per-rollout episodes)")
      ->capture_default_str();
  c->add_option("--threads", collect.threads, "worker threads")
      ->capture_default_str();
  c->add_option("--quality-exponent", collect.quality_exponent,
                "q_j = (j/(R-1))^exponent; 1 = linear")
      ->capture_default_str();
  c->add_option("--reference-episodes", collect.reference_episodes,
                "expert episodes for the reference return")
      ->capture_default_str();
  c->add_option("--compressor", compressor, "zstd | none")
      ->capture_default_str();
  c->add_option("--level", collect.compression_level, "zstd level")
      ->capture_default_str();
  c->add_flag("--restart", restart,
              "discard an interrupted collection instead of resuming");
  c->add_flag("--quiet", quiet, "no progress bar");

  std::string stats_dir, format = "table";
  CLI::App* s =
      app.add_subcommand("stats", "episode/return statistics of a dataset");
  s->add_option("dir", stats_dir, "dataset directory")->required();
  s->add_option("--format", format, "table | json")->capture_default_str();

  std::string verify_dir;
  CLI::App* v = app.add_subcommand("verify", "check the sha256 of every chunk");
  v->add_option("dir", verify_dir, "dataset directory")->required();

  std::vector<std::string> sample_dirs;
  SamplerConfig sampler;
  sampler.prefetch = 0;
  std::string quality = "all";
  int batches = 1;
  CLI::App* p =
      app.add_subcommand("sample", "draw batches with the training sampler");
  p->add_option("dirs", sample_dirs, "dataset directories (one env)")
      ->required();
  p->add_option("--batch-size", sampler.batch_size, "B")->capture_default_str();
  p->add_option("--seq-len", sampler.seq_len, "T")->capture_default_str();
  p->add_option("--quality", quality, "all | low | high")
      ->capture_default_str();
  p->add_option("--max-rollouts", sampler.max_rollouts, "0 = all")
      ->capture_default_str();
  p->add_option("--seed", sampler.seed, "seed")->capture_default_str();
  p->add_option("--batches", batches, "batches to draw")->capture_default_str();

  // Flashbax vaults (docs/datasets.md, "Flashbax vaults").
  mtmarl::data::vault::ImportVaultConfig import;
  std::string import_compressor = "zstd";
  CLI::App* iv = app.add_subcommand(
      "import-vault", "import a Flashbax vault (OG-MARL / Oryx) as a dataset");
  iv->add_option("path", import.vault_dir,
                 "the vault's uid folder (holding metadata.json)")
      ->required();
  iv->add_option("--env", import.env, "env family, e.g. lbf")->required();
  iv->add_option("--task", import.task, "task of the env, e.g. 8x8-2p-2f")
      ->required();
  iv->add_option("--out", import.out_dir, "dataset directory to create")
      ->required();
  iv->add_option("--compressor", import_compressor, "zstd | none")
      ->capture_default_str();
  iv->add_option("--level", import.compression_level, "zstd level")
      ->capture_default_str();
  iv->add_option("--reference-episodes", import.reference_episodes,
                 "expert episodes for the reference return when the vault "
                 "carries none (0 = none)")
      ->capture_default_str();
  iv->add_option("--threads", import.threads,
                 "threads for the reference episodes")
      ->capture_default_str();
  iv->add_flag("--allow-missing-chunks", import.allow_missing_chunks,
               "read a missing chunk as the fill value instead of DATA_LOSS");

  mtmarl::data::vault::ExportVaultConfig export_cfg;
  bool uncompressed_nodes = false;
  CLI::App* ev = app.add_subcommand(
      "export-vault", "write a dataset as a Flashbax vault (version 1.2)");
  ev->add_option("dir", export_cfg.dataset_dir, "dataset directory")
      ->required();
  ev->add_option("--out", export_cfg.out_dir,
                 "the vault's uid folder to create, e.g. "
                 "vaults/lbf/8x8-2p-2f.vlt/Mixed")
      ->required();
  ev->add_flag("--numbered-manifest", export_cfg.numbered_manifest,
               "OCDBT numbered manifest (manifest.<16 hex>) instead of one "
               "manifest.ocdbt");
  ev->add_flag("--uncompressed-nodes", uncompressed_nodes,
               "B+tree nodes without zstd");

  // A bad command line exits 2 as documented above (CLI11_PARSE would exit
  // with CLI11's own codes, e.g. 106); --help exits 0.
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }

  if (iv->parsed()) {
    auto comp = ParseCompressor(import_compressor);
    if (!comp.ok()) return Fail(comp.status());
    import.compressor = *comp;
    auto s = mtmarl::data::vault::ImportVault(import);
    if (!s.ok()) return Fail(s.status());
    const DatasetManifest& m = s->manifest;
    std::printf(
        "wrote %s: task %s from vault version %g, %lld episodes, %lld "
        "timesteps (%lld of %lld vault steps dropped: unfinished episodes), "
        "%d rollout(s), manifest sha256 %s\n",
        s->out_dir.c_str(), m.task.c_str(), s->vault_version,
        static_cast<long long>(m.episodes), static_cast<long long>(m.timesteps),
        static_cast<long long>(s->dropped_rows),
        static_cast<long long>(s->vault_rows), m.rollouts,
        s->manifest_sha256.c_str());
    return 0;
  }
  if (ev->parsed()) {
    export_cfg.zstd_nodes = !uncompressed_nodes;
    absl::Status st = mtmarl::data::vault::ExportVault(export_cfg);
    if (!st.ok()) return Fail(st);
    std::printf("wrote %s: Flashbax vault version %.1f\n",
                export_cfg.out_dir.c_str(),
                mtmarl::data::vault::kExportVaultVersion);
    return 0;
  }

  if (c->parsed()) {
    auto comp = ParseCompressor(compressor);
    if (!comp.ok()) return Fail(comp.status());
    collect.compressor = *comp;
    collect.resume = !restart;
    collect.show_progress = !quiet;
    auto summary = CollectDataset(collect);
    if (!summary.ok()) return Fail(summary.status());
    const DatasetManifest& m = summary->manifest;
    std::printf(
        "wrote %s: task %s, %d rollouts, %lld episodes, %lld timesteps, "
        "reference return %.4g "
        "(expert, %d episodes), %.1f episodes/s%s\n",
        summary->out_dir.c_str(), m.task.c_str(), m.rollouts,
        static_cast<long long>(m.episodes), static_cast<long long>(m.timesteps),
        m.reference.mean, m.reference.episodes, summary->episodes_per_second,
        summary->resumed_from_rollout > 0
            ? absl::StrCat(" (resumed at rollout ",
                           summary->resumed_from_rollout, ")")
                  .c_str()
            : "");
    return 0;
  }
  if (s->parsed()) {
    if (format != "table" && format != "json") {
      std::cerr << "mtdata: unknown --format '" << format
                << "' (use table or json)\n";
      return 2;
    }
    auto stats = ComputeStats(stats_dir);
    if (!stats.ok()) return Fail(stats.status());
    if (format == "json") {
      std::cout << StatsToJson(*stats).dump(2) << "\n";
    } else {
      std::cout << StatsToTable(*stats);
    }
    return 0;
  }
  if (v->parsed()) {
    auto reader = DatasetReader::Open(verify_dir);
    if (!reader.ok()) return Fail(reader.status());
    absl::Status st = (*reader)->VerifyAll();
    if (!st.ok()) return Fail(st);
    std::printf("%s: %zu chunks OK\n", verify_dir.c_str(),
                (*reader)->manifest().chunk_sha256.size());
    return 0;
  }
  if (p->parsed()) {
    auto q = ParseQualityFilter(quality);
    if (!q.ok()) return Fail(q.status());
    sampler.quality = *q;
    auto smp = Sampler::Create(sampler, sample_dirs);
    if (!smp.ok()) return Fail(smp.status());
    Batch batch;
    for (int i = 0; i < batches; ++i) {
      absl::Status st = (*smp)->Next(&batch);
      if (!st.ok()) return Fail(st);
      std::vector<int> per_task((*smp)->num_tasks(), 0);
      for (int b = 0; b < batch.batch_size; ++b)
        ++per_task[batch.task_index[b]];
      std::printf("batch %d: [B=%d, T=%d, N=%d, O=%d, A=%d]", i,
                  batch.batch_size, batch.seq_len, batch.num_agents,
                  batch.obs_width, batch.num_actions);
      for (int m = 0; m < (*smp)->num_tasks(); ++m) {
        std::printf("  %s:%d", (*smp)->task(m).name.c_str(), per_task[m]);
      }
      std::printf("\n");
    }
    return 0;
  }
  return 2;
}
