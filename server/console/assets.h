// File: server/console/assets.h
//
// The console's static files (server/console/assets/: pages, script, styles,
// the vendored uPlot), embedded into the binary at build time by
// embed_assets.cmake. Immutable; thread-safe.
#ifndef MTMARL_SERVER_CONSOLE_ASSETS_H_
#define MTMARL_SERVER_CONSOLE_ASSETS_H_

#include <cstddef>
#include <vector>

namespace mtmarl::console {

struct Asset {
  const char* name;  // file name under assets/, e.g. "app.js"
  const unsigned char* data;
  size_t size;
};

const std::vector<Asset>& EmbeddedAssets();

}  // namespace mtmarl::console

#endif  // MTMARL_SERVER_CONSOLE_ASSETS_H_
