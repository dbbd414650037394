// The fast PNG decoder against OpenCV's (libpng) on the same files, and against the pixels of PNGs
// written here with each row filter chosen by hand; damaged and unsupported files are refused.
#include "common/png_decode.h"

#include <gtest/gtest.h>
#include <libdeflate.h>

#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <vector>

namespace d3vo {
namespace {

// Smooth ramps, flat patches and noise, so that an encoder's filter heuristic uses several filters.
cv::Mat TestImage(int type, int width, int height, uint32_t seed) {
  cv::Mat m(height, width, type);
  std::mt19937 rng(seed);
  const int channels = m.channels();
  const bool wide = m.depth() == CV_16U;
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      for (int c = 0; c < channels; ++c) {
        int v;
        if (y < height / 3) {
          v = (x * 7 + y * 3 + c * 50) % 256;  // Ramps.
        } else if (y < 2 * height / 3) {
          v = (x / 8 + c) % 2 ? 200 : 30;  // Flat patches.
        } else {
          v = static_cast<int>(rng() % 256);  // Noise.
        }
        if (wide) {
          m.ptr<uint16_t>(y)[x * channels + c] = static_cast<uint16_t>(v * 257 + (x % 7));
        } else {
          m.ptr<uint8_t>(y)[x * channels + c] = static_cast<uint8_t>(v);
        }
      }
    }
  }
  return m;
}

std::vector<uint8_t> Encode(const cv::Mat& m, int compression, int strategy) {
  std::vector<uint8_t> bytes;
  EXPECT_TRUE(
      cv::imencode(".png", m, bytes, {cv::IMWRITE_PNG_COMPRESSION, compression, cv::IMWRITE_PNG_STRATEGY, strategy}));
  return bytes;
}

void ExpectSameAsOpenCv(const std::vector<uint8_t>& bytes, const std::string& what) {
  const cv::Mat reference = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(reference.empty()) << what;
  DecodedPng png;
  ASSERT_TRUE(DecodePngFast(bytes.data(), bytes.size(), &png)) << what;
  EXPECT_EQ(png.width, reference.cols) << what;
  EXPECT_EQ(png.height, reference.rows) << what;
  EXPECT_EQ(png.channels, reference.channels()) << what;
  EXPECT_EQ(png.bit_depth, reference.depth() == CV_16U ? 16 : 8) << what;
  const size_t row = reference.cols * reference.elemSize();
  ASSERT_EQ(png.pixels.size(), row * reference.rows) << what;
  for (int y = 0; y < reference.rows; ++y) {
    ASSERT_EQ(std::memcmp(png.pixels.data() + y * row, reference.ptr(y), row), 0) << what << ", row " << y;
  }
}

TEST(PngDecode, GivesOpenCvsPixelsForEveryTypeAndEncoderSetting) {
  const int types[] = {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3, CV_16UC4};
  const int strategies[] = {cv::IMWRITE_PNG_STRATEGY_DEFAULT, cv::IMWRITE_PNG_STRATEGY_FILTERED,
                            cv::IMWRITE_PNG_STRATEGY_RLE};
  for (const int type : types) {
    for (const int compression : {0, 1, 6, 9}) {
      for (const int strategy : strategies) {
        const cv::Mat m = TestImage(type, 97, 61, static_cast<uint32_t>(type * 31 + compression));
        const std::string what = "type " + std::to_string(type) + ", compression " + std::to_string(compression) +
                                 ", strategy " + std::to_string(strategy);
        ExpectSameAsOpenCv(Encode(m, compression, strategy), what);
      }
    }
  }
  // One pixel wide and one row high (filters that look left or up have nothing there).
  ExpectSameAsOpenCv(Encode(TestImage(CV_8UC1, 1, 40, 3), 6, cv::IMWRITE_PNG_STRATEGY_DEFAULT), "1x40");
  ExpectSameAsOpenCv(Encode(TestImage(CV_8UC3, 40, 1, 4), 6, cv::IMWRITE_PNG_STRATEGY_DEFAULT), "40x1");
}

// A PNG written here: the given rows (8-bit grey or RGB), each with its chosen filter.
class PngWriter {
 public:
  static std::vector<uint8_t> Write(int width, int height, int colour_type, int bit_depth, int interlace,
                                    const std::vector<uint8_t>& filtered_rows, bool with_palette = false) {
    std::vector<uint8_t> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    std::vector<uint8_t> ihdr(13, 0);
    Put32(&ihdr, 0, static_cast<uint32_t>(width));
    Put32(&ihdr, 4, static_cast<uint32_t>(height));
    ihdr[8] = static_cast<uint8_t>(bit_depth), ihdr[9] = static_cast<uint8_t>(colour_type);
    ihdr[12] = static_cast<uint8_t>(interlace);
    Chunk(&out, "IHDR", ihdr);
    if (with_palette) Chunk(&out, "PLTE", std::vector<uint8_t>(3 * 256, 7));
    libdeflate_compressor* c = libdeflate_alloc_compressor(6);
    std::vector<uint8_t> z(libdeflate_zlib_compress_bound(c, filtered_rows.size()));
    z.resize(libdeflate_zlib_compress(c, filtered_rows.data(), filtered_rows.size(), z.data(), z.size()));
    libdeflate_free_compressor(c);
    // Two IDAT chunks: the data may be split anywhere.
    const size_t half = z.size() / 2;
    Chunk(&out, "IDAT", std::vector<uint8_t>(z.begin(), z.begin() + half));
    Chunk(&out, "IDAT", std::vector<uint8_t>(z.begin() + half, z.end()));
    Chunk(&out, "IEND", {});
    return out;
  }

 private:
  static void Put32(std::vector<uint8_t>* v, size_t at, uint32_t x) {
    for (int k = 0; k < 4; ++k) (*v)[at + k] = static_cast<uint8_t>(x >> (24 - 8 * k));
  }
  static void Chunk(std::vector<uint8_t>* out, const char* type, const std::vector<uint8_t>& data) {
    std::vector<uint8_t> c(12 + data.size());
    Put32(&c, 0, static_cast<uint32_t>(data.size()));
    std::memcpy(c.data() + 4, type, 4);
    if (!data.empty()) std::memcpy(c.data() + 8, data.data(), data.size());
    Put32(&c, 8 + data.size(), libdeflate_crc32(0, c.data() + 4, 4 + data.size()));
    out->insert(out->end(), c.begin(), c.end());
  }
};

int Paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  if (pa <= pb && pa <= pc) return a;
  return pb <= pc ? b : c;
}

// Filters `pixels` (rows of n bytes, bpp bytes per pixel) row by row with the filter types given,
// as the PNG specification defines them.
std::vector<uint8_t> Filter(const std::vector<uint8_t>& pixels, size_t n, size_t bpp, const std::vector<int>& types) {
  const size_t h = pixels.size() / n;
  std::vector<uint8_t> out;
  for (size_t y = 0; y < h; ++y) {
    const int t = types[y % types.size()];
    out.push_back(static_cast<uint8_t>(t));
    for (size_t i = 0; i < n; ++i) {
      const int x = pixels[y * n + i];
      const int a = i >= bpp ? pixels[y * n + i - bpp] : 0;
      const int b = y > 0 ? pixels[(y - 1) * n + i] : 0;
      const int c = i >= bpp && y > 0 ? pixels[(y - 1) * n + i - bpp] : 0;
      const int pred = t == 0 ? 0 : t == 1 ? a : t == 2 ? b : t == 3 ? (a + b) / 2 : Paeth(a, b, c);
      out.push_back(static_cast<uint8_t>(x - pred));
    }
  }
  return out;
}

TEST(PngDecode, UndoesEachOfTheFiveRowFilters) {
  std::mt19937 rng(5);
  for (const int channels : {1, 3}) {
    const int w = 37, h = 23;
    const size_t n = static_cast<size_t>(w * channels);
    std::vector<uint8_t> pixels(n * h);
    for (uint8_t& p : pixels) p = static_cast<uint8_t>(rng() % 256);
    for (int filter = 0; filter < 5; ++filter) {
      // Every row with this filter, then all five in turn.
      for (const std::vector<int>& types : {std::vector<int>{filter}, std::vector<int>{0, 1, 2, 3, 4}}) {
        const std::vector<uint8_t> file =
            PngWriter::Write(w, h, channels == 1 ? 0 : 2, 8, 0, Filter(pixels, n, channels, types));
        DecodedPng png;
        ASSERT_TRUE(DecodePngFast(file.data(), file.size(), &png)) << "filter " << filter;
        std::vector<uint8_t> expected = pixels;
        if (channels == 3) {
          for (size_t i = 0; i < expected.size(); i += 3) std::swap(expected[i], expected[i + 2]);  // BGR.
        }
        EXPECT_EQ(png.pixels, expected) << "channels " << channels << ", filter " << filter;
      }
    }
  }
}

// Grey Paeth rows are decoded several at a time: runs of every length, broken by other filters,
// at widths down to one pixel.
TEST(PngDecode, UndoesRunsOfPaethRowsAtAnyWidth) {
  std::mt19937 rng(9);
  const std::vector<int> types = {4, 4, 4, 4, 4, 1, 4, 4, 3, 4, 4, 4, 4, 4, 4, 4, 4, 0, 4, 4, 4};
  for (const int w : {1, 2, 3, 5, 37}) {
    const int h = static_cast<int>(types.size());
    std::vector<uint8_t> pixels(static_cast<size_t>(w) * h);
    for (uint8_t& p : pixels) p = static_cast<uint8_t>(rng() % 256);
    const std::vector<uint8_t> file = PngWriter::Write(w, h, 0, 8, 0, Filter(pixels, w, 1, types));
    DecodedPng png;
    ASSERT_TRUE(DecodePngFast(file.data(), file.size(), &png)) << "width " << w;
    EXPECT_EQ(png.pixels, pixels) << "width " << w;
  }
}

TEST(PngDecode, RefusesWhatItDoesNotHandleAndDamagedFiles) {
  const int w = 16, h = 8;
  const std::vector<uint8_t> grey(static_cast<size_t>(w * h), 100);
  const std::vector<uint8_t> rows = Filter(grey, w, 1, {1});
  const std::vector<uint8_t> good = PngWriter::Write(w, h, 0, 8, 0, rows);
  DecodedPng png;
  ASSERT_TRUE(DecodePngFast(good.data(), good.size(), &png));
  // Interlaced, palette, grey + alpha, 4-bit: for the general decoder.
  const std::vector<uint8_t> interlaced = PngWriter::Write(w, h, 0, 8, 1, rows);
  EXPECT_FALSE(DecodePngFast(interlaced.data(), interlaced.size(), &png));
  const std::vector<uint8_t> palette = PngWriter::Write(w, h, 3, 8, 0, rows, true);
  EXPECT_FALSE(DecodePngFast(palette.data(), palette.size(), &png));
  const std::vector<uint8_t> grey_alpha = PngWriter::Write(w / 2, h, 4, 8, 0, rows);
  EXPECT_FALSE(DecodePngFast(grey_alpha.data(), grey_alpha.size(), &png));
  const std::vector<uint8_t> four_bit = PngWriter::Write(2 * w, h, 0, 4, 0, rows);
  EXPECT_FALSE(DecodePngFast(four_bit.data(), four_bit.size(), &png));
  // Truncated anywhere.
  for (size_t keep : {size_t{0}, size_t{8}, size_t{30}, good.size() / 2, good.size() - 13, good.size() - 1}) {
    EXPECT_FALSE(DecodePngFast(good.data(), keep, &png)) << "truncated to " << keep << " bytes";
  }
  // One flipped bit in each byte after the signature: a CRC (or the length check) catches it.
  for (size_t at = 8; at < good.size(); ++at) {
    std::vector<uint8_t> bad = good;
    bad[at] ^= 0x10;
    EXPECT_FALSE(DecodePngFast(bad.data(), bad.size(), &png)) << "byte " << at << " changed";
  }
  // Too little data for the image (the inflated length is checked).
  const std::vector<uint8_t> short_rows(rows.begin(), rows.end() - (w + 1));
  const std::vector<uint8_t> missing_row = PngWriter::Write(w, h, 0, 8, 0, short_rows);
  EXPECT_FALSE(DecodePngFast(missing_row.data(), missing_row.size(), &png));
  // An unknown filter type.
  std::vector<uint8_t> bad_filter = rows;
  bad_filter[0] = 5;
  const std::vector<uint8_t> unknown = PngWriter::Write(w, h, 0, 8, 0, bad_filter);
  EXPECT_FALSE(DecodePngFast(unknown.data(), unknown.size(), &png));
  // Not a PNG.
  const std::string jpeg = "\xff\xd8\xff\xe0 not a png";
  EXPECT_FALSE(DecodePngFast(reinterpret_cast<const uint8_t*>(jpeg.data()), jpeg.size(), &png));
}

}  // namespace
}  // namespace d3vo
