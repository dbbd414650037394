#include "common/image_io.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "common/png_decode.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

cv::Mat ReadMat(const std::string& path) {
  std::error_code ec;
  D3VO_CHECK_AS(IoError, fs::is_regular_file(path, ec), "image file " << path << " does not exist");
  // imdecode on the bytes, so that an unreadable file and a corrupt one give different messages.
  std::ifstream in(path, std::ios::binary);
  D3VO_CHECK_AS(IoError, in.good(), "cannot open image file " << path);
  std::vector<uchar> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  D3VO_CHECK_AS(IoError, !bytes.empty(), "image file " << path << " is empty");
  // A PNG states its size in the header: check it before the decoder allocates for it.
  static const uchar kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  static const uchar kPlte[4] = {'P', 'L', 'T', 'E'};  // A suggested palette: left to OpenCV.
  if (bytes.size() >= 24 && std::equal(kPngSignature, kPngSignature + 8, bytes.begin())) {
    D3VO_CHECK_AS(IoError, std::string(bytes.begin() + 12, bytes.begin() + 16) == "IHDR",
                  "image file " << path << " is corrupt (a PNG signature without an IHDR header)");
    const auto be32 = [&](size_t at) {
      return (uint64_t{bytes[at]} << 24) | (uint64_t{bytes[at + 1]} << 16) | (uint64_t{bytes[at + 2]} << 8) |
             uint64_t{bytes[at + 3]};
    };
    const uint64_t width = be32(16), height = be32(20);
    D3VO_CHECK_AS(DataError, width > 0 && height > 0 && width * height <= kMaxImagePixels,
                  "image file " << path << ": its PNG header claims " << width << "x" << height << " pixels (at most "
                                << kMaxImagePixels << " are read)");
    // Deflate packs at most about 1032 bytes into one: a file too short for the pixels its header
    // claims is cut or forged, and is refused before anything is allocated for them.
    const int bit_depth = bytes[24], colour_type = bytes[25];
    const int samples = colour_type == 2 ? 3 : colour_type == 4 ? 2 : colour_type == 6 ? 4 : 1;
    const uint64_t pixel_bytes = height * ((width * samples * std::max(bit_depth, 1) + 7) / 8);
    D3VO_CHECK_AS(IoError, static_cast<uint64_t>(bytes.size()) * 1032 >= pixel_bytes,
                  "image file " << path << " is corrupt: its PNG header claims " << width << "x" << height
                                << " pixels, more than its " << bytes.size() << " bytes can hold (truncated?)");
    // The usual dataset PNGs (non-interlaced 8/16-bit grey, RGB, RGBA) are the fast decoder's: when
    // it refuses one, the file is damaged (and libpng would only print its own lines about it).
    const bool fast_kind = bytes.size() >= 29 && bytes[28] == 0 && (bit_depth == 8 || bit_depth == 16) &&
                           (colour_type == 0 || colour_type == 2 || colour_type == 6) &&
                           std::search(bytes.begin(), bytes.end(), kPlte, kPlte + 4) == bytes.end();
    DecodedPng png;
    if (DecodePngFast(bytes.data(), bytes.size(), &png)) {
      const int depth = png.bit_depth == 16 ? CV_16U : CV_8U;
      return cv::Mat(png.height, png.width, CV_MAKETYPE(depth, png.channels), png.pixels.data()).clone();
    }
    D3VO_CHECK_AS(IoError, !fast_kind,
                  "image file " << path << " is corrupt (a chunk fails its CRC, the compressed data is damaged, or "
                                << "the file is cut short)");
  }
  // The other PNG kinds (palette, grey + alpha, interlaced, below 8 bits) and the other formats by
  // OpenCV's decoders (which say what is wrong).
  cv::Mat mat;
  try {
    mat = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    D3VO_THROW(IoError, "image file " << path << " is corrupt: " << e.what());
  }
  D3VO_CHECK_AS(IoError, !mat.empty(), "image file " << path << " is corrupt or not a supported image format");
  return mat;
}

// Converts an 8/16-bit 1/3/4-channel mat to float with values divided by the type's maximum.
cv::Mat ToUnitFloat(const cv::Mat& mat, const std::string& path) {
  double max_value;
  if (mat.depth() == CV_8U) {
    max_value = 255.0;
  } else if (mat.depth() == CV_16U) {
    max_value = 65535.0;
  } else {
    D3VO_THROW(DataError, "image " << path << " has an unsupported pixel type (expected 8- or 16-bit integers)");
  }
  cv::Mat out;
  mat.convertTo(out, CV_32F, 1.0 / max_value);
  return out;
}

void EncodeAndWrite(const std::string& path, const cv::Mat& mat, int png_compression) {
  std::vector<uchar> bytes;
  const std::string ext = fs::path(path).extension().string();
  D3VO_CHECK_AS(IoError, !ext.empty(), "cannot write image " << path << ": no file extension (expected .png)");
  bool ok = false;
  try {
    std::vector<int> params;
    if (png_compression >= 0 && (ext == ".png" || ext == ".PNG"))
      params = {cv::IMWRITE_PNG_COMPRESSION, png_compression};
    ok = cv::imencode(ext, mat, bytes, params);
  } catch (const cv::Exception& e) {
    D3VO_THROW(IoError, "cannot encode image " << path << ": " << e.what());
  }
  D3VO_CHECK_AS(IoError, ok, "cannot encode image " << path);
  WriteFileAtomically(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace

GreyImage ReadGrey(const std::string& path) {
  const cv::Mat mat = ReadMat(path);
  // Scale straight to [0, 255] so that 8-bit values stay exact.
  D3VO_CHECK_AS(DataError, mat.depth() == CV_8U || mat.depth() == CV_16U,
                "image " << path << " has an unsupported pixel type (expected 8- or 16-bit integers)");
  cv::Mat grey;
  mat.convertTo(grey, CV_32F, mat.depth() == CV_8U ? 1.0 : 255.0 / 65535.0);
  if (grey.channels() == 3) cv::cvtColor(grey, grey, cv::COLOR_BGR2GRAY);
  if (grey.channels() == 4) cv::cvtColor(grey, grey, cv::COLOR_BGRA2GRAY);
  D3VO_CHECK_AS(DataError, grey.channels() == 1, "image " << path << " has " << grey.channels() << " channels");
  GreyImage image(grey.cols, grey.rows);
  for (int y = 0; y < grey.rows; ++y) std::memcpy(image.row(y), grey.ptr<float>(y), sizeof(float) * grey.cols);
  return image;
}

RgbImage ReadRgb(const std::string& path) {
  cv::Mat unit = ToUnitFloat(ReadMat(path), path);
  if (unit.channels() == 1)
    cv::cvtColor(unit, unit, cv::COLOR_GRAY2RGB);
  else if (unit.channels() == 3)
    cv::cvtColor(unit, unit, cv::COLOR_BGR2RGB);
  else if (unit.channels() == 4)
    cv::cvtColor(unit, unit, cv::COLOR_BGRA2RGB);
  D3VO_CHECK_AS(DataError, unit.channels() == 3, "image " << path << " has " << unit.channels() << " channels");
  RgbImage image(unit.cols, unit.rows);
  for (int y = 0; y < unit.rows; ++y) std::memcpy(image.row(y), unit.ptr<float>(y), sizeof(float) * 3 * unit.cols);
  return image;
}

void WriteGrey(const std::string& path, const GreyImage& image, bool sixteen_bit, int png_compression) {
  cv::Mat mat(image.height(), image.width(), sixteen_bit ? CV_16U : CV_8U);
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) {
      const float v = std::clamp(image.at(x, y), 0.0f, 255.0f);
      if (sixteen_bit) {
        mat.at<uint16_t>(y, x) = static_cast<uint16_t>(std::lround(v * 257.0f));
      } else {
        mat.at<uint8_t>(y, x) = static_cast<uint8_t>(std::lround(v));
      }
    }
  }
  EncodeAndWrite(path, mat, png_compression);
}

void WriteRgb(const std::string& path, const RgbImage& image, int png_compression) {
  cv::Mat mat(image.height(), image.width(), CV_8UC3);
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) {
      for (int c = 0; c < 3; ++c) {  // OpenCV stores BGR.
        mat.at<cv::Vec3b>(y, x)[2 - c] =
            static_cast<uint8_t>(std::lround(255.0f * std::clamp(image.at(x, y, c), 0.0f, 1.0f)));
      }
    }
  }
  EncodeAndWrite(path, mat, png_compression);
}

GreyImage ReadDepthPng(const std::string& path) {
  const cv::Mat mat = ReadMat(path);
  D3VO_CHECK_AS(DataError, mat.type() == CV_16UC1,
                "depth map " << path << " must be a 1-channel 16-bit PNG (KITTI convention, value/256 m)");
  GreyImage depth(mat.cols, mat.rows);
  for (int y = 0; y < mat.rows; ++y) {
    for (int x = 0; x < mat.cols; ++x) depth.at(x, y) = mat.at<uint16_t>(y, x) / 256.0f;
  }
  return depth;
}

void WriteDepthPng(const std::string& path, const GreyImage& depth, int png_compression) {
  cv::Mat mat(depth.height(), depth.width(), CV_16UC1);
  for (int y = 0; y < depth.height(); ++y) {
    for (int x = 0; x < depth.width(); ++x) {
      const float d = depth.at(x, y);
      const long v = (std::isfinite(d) && d > 0) ? std::lround(d * 256.0f) : 0;
      mat.at<uint16_t>(y, x) = static_cast<uint16_t>(v > 65535 ? 0 : v);
    }
  }
  EncodeAndWrite(path, mat, png_compression);
}

GreyImage ReadPfm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  D3VO_CHECK_AS(IoError, in.good(), "cannot open float map " << path);
  std::string magic;
  int width = 0, height = 0;
  double scale = 0;
  in >> magic >> width >> height >> scale;
  D3VO_CHECK_AS(DataError, in.good() && magic == "Pf" && width > 0 && height > 0 && scale != 0,
                "float map " << path << " has no valid PFM header (expected 'Pf', width, height, scale)");
  D3VO_CHECK_AS(DataError, scale < 0, "float map " << path << " is big-endian; only little-endian PFM is supported");
  in.get();  // The single whitespace after the scale.
  // The header's size must match the file's before anything is allocated for it.
  const std::streamoff header = in.tellg();
  std::error_code ec;
  const uintmax_t file_size = fs::file_size(path, ec);
  const uint64_t expected = uint64_t{sizeof(float)} * static_cast<uint64_t>(width) * static_cast<uint64_t>(height);
  D3VO_CHECK_AS(DataError,
                !ec && header > 0 && static_cast<uint64_t>(width) * static_cast<uint64_t>(height) <= kMaxImagePixels &&
                    file_size - static_cast<uintmax_t>(header) == expected,
                "float map " << path << ": its header claims " << width << "x" << height << " floats (" << expected
                             << " bytes) but the file holds " << (ec ? 0 : file_size - header) << " bytes after it");
  GreyImage image(width, height);
  // PFM stores rows bottom to top.
  for (int y = height - 1; y >= 0; --y) {
    in.read(reinterpret_cast<char*>(image.row(y)), sizeof(float) * width);
  }
  D3VO_CHECK_AS(DataError, in.good(),
                "float map " << path << " is truncated (expected " << width << "x" << height << " floats)");
  return image;
}

void WritePfm(const std::string& path, const GreyImage& image) {
  std::ostringstream out;
  out << "Pf\n" << image.width() << ' ' << image.height() << "\n-1\n";
  for (int y = image.height() - 1; y >= 0; --y) {
    out.write(reinterpret_cast<const char*>(image.row(y)), sizeof(float) * image.width());
  }
  WriteFileAtomically(path, out.str());
}

}  // namespace d3vo
