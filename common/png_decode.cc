#include "common/png_decode.h"

#include <libdeflate.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <memory>

namespace d3vo {
namespace {

uint32_t BigEndian32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

// The PNG specification's Paeth predictor of a pixel byte from its left (a), upper (b) and upper
// left (c) neighbours: a if pa <= pb and pa <= pc, else b if pb <= pc, else c. Selected with masks,
// not branches: on camera images the choice is close to random, and with one byte per pixel every
// byte waits for the one before it, so a mispredicted branch stalls the whole row.
inline uint8_t Paeth(int a, int b, int c) {
  const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
  const int not_a = -static_cast<int>((pb < pa) | (pc < pa));
  const int use_c = -static_cast<int>(pc < pb);
  const int bc = (b & ~use_c) | (c & use_c);
  return static_cast<uint8_t>((a & ~not_a) | (bc & not_a));
}

// Undoes one row's filter: `raw` (its filter bytes after the type byte) into `row`, with `prior`
// the previous row already unfiltered (zeros for the first). Returns false for an unknown type.
bool Unfilter(uint8_t type, const uint8_t* raw, const uint8_t* prior, uint8_t* row, size_t n, size_t bpp) {
  switch (type) {
    case 0:
      std::memcpy(row, raw, n);
      return true;
    case 1:
      for (size_t i = 0; i < bpp && i < n; ++i) row[i] = raw[i];
      for (size_t i = bpp; i < n; ++i) row[i] = static_cast<uint8_t>(raw[i] + row[i - bpp]);
      return true;
    case 2:
      for (size_t i = 0; i < n; ++i) row[i] = static_cast<uint8_t>(raw[i] + prior[i]);
      return true;
    case 3:
      for (size_t i = 0; i < bpp && i < n; ++i) row[i] = static_cast<uint8_t>(raw[i] + (prior[i] >> 1));
      for (size_t i = bpp; i < n; ++i) row[i] = static_cast<uint8_t>(raw[i] + ((row[i - bpp] + prior[i]) >> 1));
      return true;
    case 4:
      for (size_t i = 0; i < bpp && i < n; ++i) row[i] = static_cast<uint8_t>(raw[i] + prior[i]);  // a = c = 0.
      for (size_t i = bpp; i < n; ++i)
        row[i] = static_cast<uint8_t>(raw[i] + Paeth(row[i - bpp], prior[i], prior[i - bpp]));
      return true;
    default:
      return false;
  }
}

// Undoes the Paeth filter of `kRows` consecutive rows of one byte per pixel (8-bit grey), row k's
// prior being row k - 1 (`prior` for the first). One row's bytes form a single dependency chain
// (each byte waits for the one on its left), so the rows are decoded side by side, each one byte
// behind the row above, whose byte it needs: independent chains the processor overlaps (1.9x the
// row-at-a-time loop on a 752x480 camera frame, same bytes).
template <int kRows>
void UnpaethGreyRows(const uint8_t* const* raw, const uint8_t* prior, uint8_t* const* row, size_t n) {
  const uint8_t* above[kRows];
  int a[kRows], c[kRows];  // Left and upper-left neighbours of the next byte (0 before the first).
  for (int k = 0; k < kRows; ++k) above[k] = k == 0 ? prior : row[k - 1], a[k] = 0, c[k] = 0;
  const auto step = [&](int k, size_t j) {
    const int b = above[k][j];
    a[k] = (raw[k][j] + Paeth(a[k], b, c[k])) & 0xff;
    row[k][j] = static_cast<uint8_t>(a[k]);
    c[k] = b;
  };
  const size_t steps = n + kRows - 1;  // Row k handles byte s - k at step s.
  for (size_t s = 0; s < steps; ++s) {
    if (s >= kRows - 1 && s < n) {
      for (int k = 0; k < kRows; ++k) step(k, s - k);
    } else {
      for (int k = 0; k < kRows; ++k) {
        if (s >= static_cast<size_t>(k) && s - k < n) step(k, s - k);
      }
    }
  }
}

struct FreeDecompressor {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

}  // namespace

bool DecodePngFast(const uint8_t* bytes, size_t size, DecodedPng* out) {
  static const uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (size < 8 + 25 || !std::equal(kSignature, kSignature + 8, bytes)) return false;
  // The chunks: IHDR first, the IDAT data gathered, up to IEND; every CRC checked.
  std::vector<uint8_t> compressed;
  uint32_t width = 0, height = 0;
  int bit_depth = 0, colour_type = -1;
  bool ended = false;
  size_t at = 8;
  for (bool first = true; at + 12 <= size; first = false) {
    const uint32_t length = BigEndian32(bytes + at);
    if (length > size - at - 12) return false;  // Truncated.
    const uint8_t* type = bytes + at + 4;
    const uint8_t* data = type + 4;
    if (libdeflate_crc32(0, type, length + 4) != BigEndian32(data + length)) return false;
    if (first) {
      if (std::memcmp(type, "IHDR", 4) != 0 || length != 13) return false;
      width = BigEndian32(data), height = BigEndian32(data + 4);
      bit_depth = data[8], colour_type = data[9];
      // Compression and filter method 0 are the only ones defined; interlacing is left to others.
      if (data[10] != 0 || data[11] != 0 || data[12] != 0) return false;
    } else if (std::memcmp(type, "IDAT", 4) == 0) {
      compressed.insert(compressed.end(), data, data + length);
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      ended = true;
      break;
    } else if (std::memcmp(type, "PLTE", 4) == 0) {
      return false;
    }
    at += 12 + size_t{length};
  }
  if (!ended || compressed.empty() || width == 0 || height == 0) return false;
  // Grey, RGB, RGBA; not palette (3) or grey + alpha (4).
  const int channels = colour_type == 0 ? 1 : colour_type == 2 ? 3 : colour_type == 6 ? 4 : 0;
  if (channels == 0) return false;
  if (bit_depth != 8 && bit_depth != 16) return false;
  const size_t bpp = static_cast<size_t>(channels) * static_cast<size_t>(bit_depth / 8);
  const uint64_t row_bytes = uint64_t{width} * bpp;
  const uint64_t raw_bytes = uint64_t{height} * (row_bytes + 1);
  if (raw_bytes > (uint64_t{1} << 34)) return false;  // (Callers check the size before; this bounds it.)

  thread_local std::unique_ptr<libdeflate_decompressor, FreeDecompressor> decompressor(libdeflate_alloc_decompressor());
  if (!decompressor) return false;
  std::vector<uint8_t> raw(static_cast<size_t>(raw_bytes));
  size_t inflated = 0;
  if (libdeflate_zlib_decompress(decompressor.get(), compressed.data(), compressed.size(), raw.data(), raw.size(),
                                 &inflated) != LIBDEFLATE_SUCCESS ||
      inflated != raw.size()) {
    return false;
  }

  out->width = static_cast<int>(width), out->height = static_cast<int>(height);
  out->channels = channels, out->bit_depth = bit_depth;
  const size_t n = static_cast<size_t>(row_bytes);
  out->pixels.assign(static_cast<size_t>(height) * n, 0);
  const std::vector<uint8_t> zeros(n, 0);
  constexpr int kGroup = 4;
  for (size_t y = 0; y < height;) {
    const uint8_t* line = raw.data() + y * (n + 1);
    uint8_t* row = out->pixels.data() + y * n;
    const uint8_t* prior = y > 0 ? row - n : zeros.data();
    if (bpp == 1 && y + kGroup <= height) {
      bool paeth = true;
      for (int k = 0; k < kGroup; ++k) paeth = paeth && line[k * (n + 1)] == 4;
      if (paeth) {
        const uint8_t* raws[kGroup];
        uint8_t* rows[kGroup];
        for (int k = 0; k < kGroup; ++k) raws[k] = line + k * (n + 1) + 1, rows[k] = row + k * n;
        UnpaethGreyRows<kGroup>(raws, prior, rows, n);
        y += kGroup;
        continue;
      }
    }
    if (!Unfilter(line[0], line + 1, prior, row, n, bpp)) return false;
    ++y;
  }
  // OpenCV's conventions: native-order 16-bit samples (PNG stores them big-endian), B and R swapped.
  uint8_t* p = out->pixels.data();
  const size_t samples = out->pixels.size() / static_cast<size_t>(bit_depth / 8);
#if __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
  if (bit_depth == 16) {
    for (size_t i = 0; i < samples; ++i) std::swap(p[2 * i], p[2 * i + 1]);
  }
#else
  (void)samples;
#endif
  if (channels >= 3) {
    const size_t sample = static_cast<size_t>(bit_depth / 8);
    for (size_t i = 0; i < static_cast<size_t>(width) * height; ++i) {
      uint8_t* px = p + i * bpp;
      for (size_t k = 0; k < sample; ++k) std::swap(px[k], px[2 * sample + k]);
    }
  }
  return true;
}

}  // namespace d3vo
