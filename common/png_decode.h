// A fast decoder for the PNG images datasets hold (camera frames, 16-bit depth maps): the whole
// compressed stream inflated in one call (libdeflate, about twice zlib's speed) and the row filters
// undone without per-byte branches. libpng spends about 3 ms on a 752x480 grey frame, this about
// 1 ms. Anything it does not handle is left to the caller's general decoder.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace d3vo {

// A decoded PNG in OpenCV's conventions (what cv::imdecode with IMREAD_UNCHANGED gives): rows of
// `channels` interleaved samples, colour as B, G, R (A), 16-bit samples in native byte order.
struct DecodedPng {
  int width = 0, height = 0;
  int channels = 0;             // 1 (grey), 3 (BGR) or 4 (BGRA).
  int bit_depth = 0;            // 8 or 16.
  std::vector<uint8_t> pixels;  // height rows of width * channels * bit_depth / 8 bytes.
};

// Decodes a non-interlaced 8- or 16-bit grey, RGB or RGBA PNG. Returns false, with `out`
// unspecified, for every other file: other PNG types (palette, grey + alpha, bit depths below 8,
// interlaced), a damaged or truncated one (chunk CRCs, the zlib stream's checksum and its length
// are all checked), or no PNG at all; the general decoder then decodes it or reports what is wrong.
bool DecodePngFast(const uint8_t* bytes, size_t size, DecodedPng* out);

}  // namespace d3vo
