// Image and depth-map files through OpenCV: 8- and 16-bit PNG, KITTI 16-bit depth PNG, PFM floats.
//
// Every reader throws IoError naming the file when it is missing, unreadable or corrupt, and
// DataError when its content is not what was asked for (e.g. expected size).
#pragma once

#include <cstdint>
#include <string>

#include "common/files.h"
#include "common/image.h"

namespace d3vo {

// Images larger than this (pixels) are refused from their header, before decoding (1 gigabyte of floats).
constexpr uint64_t kMaxImagePixels = uint64_t{1} << 28;

// Grey intensities in [0, 255] from an 8-bit (exact) or 16-bit (x 255/65535) file; colour
// files are converted to luminance.
GreyImage ReadGrey(const std::string& path);
// RGB in [0, 1] from 8- or 16-bit files; grey files are copied to the three channels.
RgbImage ReadRgb(const std::string& path);

// Writers take `png_compression`: the zlib level 0..9 of PNG files, -1 for OpenCV's default (3).
// Writes grey values in [0, 255] (clamped, rounded) as an 8-bit file, or scaled to 16 bit (x257).
void WriteGrey(const std::string& path, const GreyImage& image, bool sixteen_bit = false, int png_compression = -1);
// Writes RGB in [0, 1] (clamped) as an 8-bit file.
void WriteRgb(const std::string& path, const RgbImage& image, int png_compression = -1);

// KITTI depth convention: uint16 PNG, depth = value / 256 metres, 0 = no depth.
// Depths <= 0, non-finite or beyond 255.99 m are written as 0.
GreyImage ReadDepthPng(const std::string& path);
void WriteDepthPng(const std::string& path, const GreyImage& depth, int png_compression = -1);

// Portable Float Map ("Pf", one channel, little endian), exact float32 round trip.
GreyImage ReadPfm(const std::string& path);
void WritePfm(const std::string& path, const GreyImage& image);

// Throws DataError naming `path` unless the image is width x height.
template <int C>
void CheckImageSize(const Image<C>& image, int width, int height, const std::string& path) {
  D3VO_CHECK_AS(
      DataError, image.width() == width && image.height() == height,
      "image " << path << " is " << image.width() << "x" << image.height() << ", expected " << width << "x" << height);
}

}  // namespace d3vo
