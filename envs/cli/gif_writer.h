// File: envs/cli/gif_writer.h
//
// Writes a sequence of Canvas frames as a looping animated GIF (giflib).
// Colors: the exact palette when the frames use <= 256 distinct colors, else
// a fixed 3-3-2 quantisation. Frames of different sizes are padded (white) to
// the largest. The file is written to "<path>.tmp" and renamed, so a failure
// never leaves a partial GIF. Stateless; thread-safe.
#ifndef MTMARL_ENVS_CLI_GIF_WRITER_H_
#define MTMARL_ENVS_CLI_GIF_WRITER_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "envs/core/canvas.h"

namespace mtmarl::envs {

// `delay_cs`: time per frame in 1/100 s.
absl::Status WriteGif(const std::string& path,
                      const std::vector<Canvas>& frames, int delay_cs);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CLI_GIF_WRITER_H_
