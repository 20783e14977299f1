// File: envs/core/canvas.h
//
// A small RGB raster that envs draw animation frames into (`mtenv render
// --gif`). Families override Env::DrawFrame and paint their cells as colored
// squares with FillRect; the CLI turns a sequence of canvases into a GIF.
// Envs that do not override DrawFrame get DrawTextFrame(): every character of
// their ASCII Render() becomes one colored cell (generic fallback).
//
// A Canvas owns its pixels. Not thread-safe; header-only.
#ifndef MTMARL_ENVS_CORE_CANVAS_H_
#define MTMARL_ENVS_CORE_CANVAS_H_

#include <cstdint>
#include <string>
#include <vector>

namespace mtmarl::envs {

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
  bool operator==(const Rgb& o) const {
    return r == o.r && g == o.g && b == o.b;
  }
};

class Canvas {
 public:
  Canvas() = default;
  Canvas(int width, int height, Rgb background = {255, 255, 255}) {
    Resize(width, height, background);
  }
  void Resize(int width, int height, Rgb background = {255, 255, 255}) {
    width_ = width < 0 ? 0 : width;
    height_ = height < 0 ? 0 : height;
    pixels_.assign(static_cast<size_t>(width_) * height_, background);
  }
  int width() const { return width_; }
  int height() const { return height_; }
  const std::vector<Rgb>& pixels() const { return pixels_; }
  Rgb at(int x, int y) const {
    return pixels_[static_cast<size_t>(y) * width_ + x];
  }
  void Set(int x, int y, Rgb c) {
    if (x >= 0 && y >= 0 && x < width_ && y < height_) {
      pixels_[static_cast<size_t>(y) * width_ + x] = c;
    }
  }
  // Fills [x, x+w) x [y, y+h), clipped to the canvas.
  void FillRect(int x, int y, int w, int h, Rgb c) {
    for (int yy = y; yy < y + h; ++yy) {
      for (int xx = x; xx < x + w; ++xx) Set(xx, yy, c);
    }
  }
  // Grid helper: fills cell (row, col) of a grid of `cell`-pixel squares,
  // leaving `inset` pixels of margin on every side.
  void FillCell(int row, int col, int cell, Rgb c, int inset = 0) {
    FillRect(col * cell + inset, row * cell + inset, cell - 2 * inset,
             cell - 2 * inset, c);
  }

 private:
  int width_ = 0;
  int height_ = 0;
  std::vector<Rgb> pixels_;
};

// Generic fallback: draws the lines of `text` with one `cell`-pixel square per
// character; spaces and '.' are background, letters/digits get stable colors.
inline void DrawTextFrame(const std::string& text, int cell, Canvas* canvas) {
  int rows = 0, cols = 0, col = 0;
  for (char ch : text) {
    if (ch == '\n') {
      ++rows;
      col = 0;
    } else if (++col > cols) {
      cols = col;
    }
  }
  if (col > 0) ++rows;
  canvas->Resize(cols * cell, rows * cell, {250, 250, 250});
  int r = 0, c = 0;
  for (char ch : text) {
    if (ch == '\n') {
      ++r;
      c = 0;
      continue;
    }
    if (ch != ' ' && ch != '.') {
      const unsigned h = static_cast<unsigned char>(ch) * 2654435761u;
      Rgb color{static_cast<uint8_t>(40 + (h >> 8) % 180),
                static_cast<uint8_t>(40 + (h >> 16) % 180),
                static_cast<uint8_t>(40 + (h >> 24) % 180)};
      if (ch == '#') color = {60, 60, 60};
      canvas->FillCell(r, c, cell, color, 1);
    }
    ++c;
  }
}

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CORE_CANVAS_H_
