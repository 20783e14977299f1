#include "envs/cli/gif_writer.h"

#include <gif_lib.h>

#include <algorithm>
#include <cstdio>
#include <map>
#include <tuple>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"

namespace mtmarl::envs {
namespace {

int Key(Rgb c) { return (c.r << 16) | (c.g << 8) | c.b; }

}  // namespace

absl::Status WriteGif(const std::string& path,
                      const std::vector<Canvas>& frames, int delay_cs) {
  if (frames.empty()) return absl::InvalidArgumentError("GIF: no frames");
  int w = 0, h = 0;
  for (const Canvas& c : frames) {
    w = std::max(w, c.width());
    h = std::max(h, c.height());
  }
  if (w <= 0 || h <= 0 || w > 65535 || h > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("GIF: bad frame size ", w, "x", h));
  }
  // Palette.
  std::map<int, int> index;
  index[Key({255, 255, 255})] = 0;
  bool exact = true;
  for (const Canvas& c : frames) {
    for (const Rgb& p : c.pixels()) {
      if (index.emplace(Key(p), static_cast<int>(index.size())).second &&
          index.size() > 256) {
        exact = false;
        break;
      }
    }
    if (!exact) break;
  }
  ColorMapObject* map = GifMakeMapObject(256, nullptr);
  if (map == nullptr) return absl::InternalError("GIF: out of memory");
  for (int i = 0; i < 256; ++i) {
    map->Colors[i] = GifColorType{255, 255, 255};
  }
  if (exact) {
    for (const auto& [k, i] : index) {
      map->Colors[i] = GifColorType{static_cast<GifByteType>(k >> 16),
                                    static_cast<GifByteType>((k >> 8) & 255),
                                    static_cast<GifByteType>(k & 255)};
    }
  } else {
    for (int i = 0; i < 256; ++i) {
      map->Colors[i] =
          GifColorType{static_cast<GifByteType>(((i >> 5) & 7) * 255 / 7),
                       static_cast<GifByteType>(((i >> 2) & 7) * 255 / 7),
                       static_cast<GifByteType>((i & 3) * 255 / 3)};
    }
  }
  auto lookup = [&](Rgb p) -> GifByteType {
    if (exact) return static_cast<GifByteType>(index[Key(p)]);
    return static_cast<GifByteType>(((p.r >> 5) << 5) | ((p.g >> 5) << 2) |
                                    (p.b >> 6));
  };
  const std::string tmp = path + ".tmp";
  int err = 0;
  GifFileType* gif = EGifOpenFileName(tmp.c_str(), false, &err);
  if (gif == nullptr) {
    GifFreeMapObject(map);
    return absl::InvalidArgumentError(
        absl::StrCat("cannot write GIF '", path, "': ", GifErrorString(err)));
  }
  auto fail = [&](const char* what) {
    int close_err = 0;
    EGifCloseFile(gif, &close_err);
    std::remove(tmp.c_str());
    return absl::InternalError(
        absl::StrCat("GIF: ", what, " failed for '", path, "'"));
  };
  EGifSetGifVersion(gif, true);
  if (EGifPutScreenDesc(gif, w, h, 8, 0, map) == GIF_ERROR) {
    GifFreeMapObject(map);
    return fail("screen descriptor");
  }
  GifFreeMapObject(map);
  // Loop forever (NETSCAPE2.0 application extension).
  const unsigned char loop[3] = {1, 0, 0};
  if (EGifPutExtensionLeader(gif, APPLICATION_EXT_FUNC_CODE) == GIF_ERROR ||
      EGifPutExtensionBlock(gif, 11, "NETSCAPE2.0") == GIF_ERROR ||
      EGifPutExtensionBlock(gif, 3, loop) == GIF_ERROR ||
      EGifPutExtensionTrailer(gif) == GIF_ERROR) {
    return fail("loop extension");
  }
  std::vector<GifByteType> line(w);
  for (const Canvas& c : frames) {
    const unsigned char gce[4] = {
        0, static_cast<unsigned char>(delay_cs & 255),
        static_cast<unsigned char>((delay_cs >> 8) & 255), 0};
    if (EGifPutExtension(gif, GRAPHICS_EXT_FUNC_CODE, 4, gce) == GIF_ERROR) {
      return fail("frame delay");
    }
    if (EGifPutImageDesc(gif, 0, 0, w, h, false, nullptr) == GIF_ERROR) {
      return fail("image descriptor");
    }
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        line[x] = (x < c.width() && y < c.height()) ? lookup(c.at(x, y)) : 0;
      }
      if (EGifPutLine(gif, line.data(), w) == GIF_ERROR)
        return fail("pixel data");
    }
  }
  if (EGifCloseFile(gif, &err) == GIF_ERROR) {
    std::remove(tmp.c_str());
    return absl::InternalError(
        absl::StrCat("GIF: closing '", path, "': ", GifErrorString(err)));
  }
  return PublishFileAtomic(tmp, path);
}

}  // namespace mtmarl::envs
