# mtmarl_console: mtcoord's read-only web console (docs/console.md) on
# CivetWeb (Debian's libcivetweb-dev, the server prometheus-cpp's /metrics
# already runs on). Its pages, script and the vendored uPlot (assets/) are
# embedded into the library at build time: no network, no files beside the
# binary.
find_package(civetweb CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)

set(MTMARL_CONSOLE_ASSETS index.html app.js style.css uplot.min.js uplot.min.css
    uplot.LICENSE)
set(_assets_cc ${CMAKE_CURRENT_BINARY_DIR}/console_assets.cc)
set(_asset_paths "")
foreach(a ${MTMARL_CONSOLE_ASSETS})
  list(APPEND _asset_paths ${CMAKE_CURRENT_SOURCE_DIR}/assets/${a})
endforeach()
string(REPLACE ";" "\\;" _assets_arg "${MTMARL_CONSOLE_ASSETS}")
add_custom_command(OUTPUT ${_assets_cc}
  COMMAND ${CMAKE_COMMAND} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/assets
          "-DASSETS=${_assets_arg}" -DOUT=${_assets_cc}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  DEPENDS ${_asset_paths} ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  COMMENT "Embedding the console's assets")

mtmarl_cc_library(NAME mtmarl_console
  SRCS console.cc console_api.cc tls_front.cc ${_assets_cc}
  HDRS console.h console_internal.h assets.h tls_front.h
  DEPS mtmarl_store mtmarl_coord_service civetweb::civetweb-cpp OpenSSL::SSL
       OpenSSL::Crypto absl::strings absl::status absl::statusor)

# Two small sweeps driven through the worker protocol (console tests).
mtmarl_cc_library(NAME mtmarl_console_fixture
  SRCS console_fixture.cc HDRS console_fixture.h
  DEPS mtmarl_store mtmarl_sweep mtmarl_common)

# In-process: a Store populated with a finished and a running sweep, the
# console over loopback (plain and TLS), tokens, cookies, JSON.
mtmarl_cc_test(NAME console_test SRCS console_test.cc
  DEPS mtmarl_console mtmarl_console_fixture OpenSSL::SSL nlohmann_json::nlohmann_json
  LABELS integration TIMEOUT 120)
