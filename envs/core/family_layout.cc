#include "envs/core/family_layout.h"

#include <algorithm>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace mtmarl::envs {

absl::StatusOr<FamilyLayout> FamilyLayout::Create(
    absl::Span<const Task* const> tasks, bool with_agent_id) {
  if (tasks.empty())
    return absl::InvalidArgumentError("FamilyLayout: no tasks given");
  for (const Task* t : tasks) {
    if (t == nullptr)
      return absl::InvalidArgumentError("FamilyLayout: null task");
  }
  const Task& first = *tasks[0];
  const std::vector<ObsBlock>& ref = first.spec.blocks;
  if (ref.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FamilyLayout: task ", first.name, " declares no observation blocks"));
  }
  FamilyLayout layout;
  layout.with_agent_id_ = with_agent_id;
  layout.block_max_count_.assign(ref.size(), 0);
  for (const ObsBlock& b : ref) layout.pads_.push_back(b.pad);
  for (const Task* t : tasks) {
    const EnvSpec& spec = t->spec;
    if (spec.family != first.spec.family) {
      return absl::InvalidArgumentError(
          absl::StrCat("FamilyLayout: task ", t->name, " is of family '",
                       spec.family, "', expected '", first.spec.family, "'"));
    }
    if (std::find(layout.tasks_.begin(), layout.tasks_.end(), t) !=
        layout.tasks_.end()) {
      return absl::InvalidArgumentError(
          absl::StrCat("FamilyLayout: task ", t->name, " given twice"));
    }
    if (spec.num_agents < 1 || spec.num_actions < 1) {
      return absl::InvalidArgumentError(absl::StrCat(
          "FamilyLayout: task ", t->name, " has no agents or no actions"));
    }
    if (spec.blocks.size() != ref.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "FamilyLayout: task ", t->name, " has ", spec.blocks.size(),
          " observation blocks, ", first.name, " has ", ref.size()));
    }
    int total = 0;
    for (size_t k = 0; k < ref.size(); ++k) {
      const ObsBlock& b = spec.blocks[k];
      if (b.name != ref[k].name || b.width != ref[k].width ||
          b.pad != ref[k].pad) {
        return absl::InvalidArgumentError(absl::StrCat(
            "FamilyLayout: block ", k, " of task ", t->name, " is '", b.name,
            "' (width ", b.width, ") but '", ref[k].name, "' (width ",
            ref[k].width, ") in ", first.name,
            " (names, widths and pad values must agree)"));
      }
      if (b.count < 0 || b.width < 1 ||
          static_cast<int>(b.pad.size()) != b.width) {
        return absl::InvalidArgumentError(
            absl::StrCat("FamilyLayout: block '", b.name, "' of task ", t->name,
                         " has a bad count, width or pad size"));
      }
      total += b.count * b.width;
      layout.block_max_count_[k] =
          std::max(layout.block_max_count_[k], b.count);
    }
    if (total != spec.obs_dim) {
      return absl::InvalidArgumentError(
          absl::StrCat("FamilyLayout: blocks of task ", t->name, " cover ",
                       total, " features, obs_dim is ", spec.obs_dim));
    }
    layout.max_agents_ = std::max(layout.max_agents_, spec.num_agents);
    layout.max_actions_ = std::max(layout.max_actions_, spec.num_actions);
    layout.tasks_.push_back(t);
  }
  const int id_width = with_agent_id ? layout.max_agents_ : 0;
  layout.obs_width_ = id_width;
  for (size_t k = 0; k < ref.size(); ++k) {
    layout.obs_width_ += layout.block_max_count_[k] * ref[k].width;
  }
  for (const Task* t : layout.tasks_) {
    std::vector<BlockCopy> copies;
    int src = 0, dst = id_width;
    for (size_t k = 0; k < ref.size(); ++k) {
      const ObsBlock& b = t->spec.blocks[k];
      copies.push_back(BlockCopy{src, dst, b.count, layout.block_max_count_[k],
                                 b.width, static_cast<int>(k)});
      src += b.count * b.width;
      dst += layout.block_max_count_[k] * b.width;
    }
    layout.copies_.push_back(std::move(copies));
  }
  return layout;
}

int FamilyLayout::IndexOf(const Task* task) const {
  for (size_t i = 0; i < tasks_.size(); ++i) {
    if (tasks_[i] == task) return static_cast<int>(i);
  }
  return -1;
}

void FamilyLayout::PadObservation(int task_index, int agent,
                                  absl::Span<const float> native,
                                  absl::Span<float> out) const {
  float* o = out.data();
  if (with_agent_id_) {
    std::fill(o, o + max_agents_, 0.f);
    o[agent] = 1.f;
  }
  // Plain loops: blocks are a few floats, where memcpy calls cost more.
  const float* in = native.data();
  for (const BlockCopy& c : copies_[task_index]) {
    const int n = c.count * c.width;
    float* dst = o + c.dst_offset;
    const float* src = in + c.src_offset;
    for (int k = 0; k < n; ++k) dst[k] = src[k];
    const float* pad = pads_[c.block].data();
    float* p = dst + n;
    for (int e = c.count; e < c.max_count; ++e, p += c.width) {
      for (int k = 0; k < c.width; ++k) p[k] = pad[k];
    }
  }
}

void FamilyLayout::PadObservations(int task_index,
                                   absl::Span<const float> native,
                                   absl::Span<float> out) const {
  const EnvSpec& spec = tasks_[task_index]->spec;
  const size_t in_row = spec.obs_dim, out_row = obs_width_;
  for (int i = 0; i < spec.num_agents; ++i) {
    PadObservation(task_index, i, native.subspan(i * in_row, in_row),
                   out.subspan(i * out_row, out_row));
  }
  std::fill(out.data() + spec.num_agents * out_row,
            out.data() + max_agents_ * out_row, 0.f);
}

void FamilyLayout::PadActionMasks(int task_index,
                                  absl::Span<const uint8_t> native,
                                  absl::Span<uint8_t> out) const {
  const EnvSpec& spec = tasks_[task_index]->spec;
  const int a = spec.num_actions;
  for (int i = 0; i < max_agents_; ++i) {
    uint8_t* o = out.data() + static_cast<size_t>(i) * max_actions_;
    if (i < spec.num_agents) {
      std::memcpy(o, native.data() + static_cast<size_t>(i) * a, a);
      std::fill(o + a, o + max_actions_, uint8_t{0});
    } else {
      std::fill(o, o + max_actions_, uint8_t{0});
      o[0] = 1;
    }
  }
}

}  // namespace mtmarl::envs
