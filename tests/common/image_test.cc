#include "common/image.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "common/error.h"
#include "common/image_io.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

// A smooth analytic image with a closed-form gradient, so that interpolation error cannot hide a wrong sign.
double Analytic(double x, double y) { return 100 + 50 * std::sin(0.11 * x) * std::cos(0.07 * y); }
Vec2 AnalyticGradient(double x, double y) {
  return Vec2(50 * 0.11 * std::cos(0.11 * x) * std::cos(0.07 * y),
              -50 * 0.07 * std::sin(0.11 * x) * std::sin(0.07 * y));
}

GreyImage AnalyticImage(int w, int h) {
  GreyImage image(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) image.at(x, y) = static_cast<float>(Analytic(x, y));
  return image;
}

TEST(SampleBilinear, ExactOnPixelsAndLinearInBetween) {
  GreyImage image(3, 2);
  image.at(0, 0) = 0;
  image.at(1, 0) = 10;
  image.at(2, 0) = 20;
  image.at(0, 1) = 100;
  image.at(1, 1) = 110;
  image.at(2, 1) = 120;
  float value;
  Vec2 gradient;
  ASSERT_TRUE(SampleBilinear(image, 1, 1, &value, &gradient));
  EXPECT_FLOAT_EQ(value, 110);
  ASSERT_TRUE(SampleBilinear(image, 0.5, 0.25, &value, &gradient));
  EXPECT_FLOAT_EQ(value, 5 + 25);
  EXPECT_MATRIX_NEAR(gradient, Vec2(10, 100), 1e-9);
  ASSERT_TRUE(SampleBilinear(image, 2, 1, &value));  // The far corner is inside.
  EXPECT_FLOAT_EQ(value, 120);
  EXPECT_FALSE(SampleBilinear(image, -0.01, 0, &value));
  EXPECT_FALSE(SampleBilinear(image, 2.01, 0, &value));
  EXPECT_FALSE(SampleBilinear(image, 0, std::nan(""), &value));
}

TEST(SampleBilinear, GradientMatchesAnalyticImageAndFiniteDifferences) {
  const GreyImage image = AnalyticImage(120, 90);
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> ux(2, 117), uy(2, 87);
  for (int trial = 0; trial < 200; ++trial) {
    const double x = ux(rng), y = uy(rng);
    float value;
    Vec2 gradient;
    ASSERT_TRUE(SampleBilinear(image, x, y, &value, &gradient));
    // Bilinear error bound: (|I_xx| + |I_yy|) / 8 <= (50 * 0.11^2 + 50 * 0.07^2) / 8 = 0.106.
    EXPECT_NEAR(value, Analytic(x, y), 0.11);
    // Bilinear gradients approximate the true one to the curvature over one pixel.
    EXPECT_MATRIX_NEAR(gradient, AnalyticGradient(x, y), 0.35);
    // And equal the finite difference of the interpolant itself (inside a cell).
    const double h = 1e-4;
    float xp, xm, yp, ym;
    SampleBilinear(image, x + h, y, &xp);
    SampleBilinear(image, x - h, y, &xm);
    SampleBilinear(image, x, y + h, &yp);
    SampleBilinear(image, x, y - h, &ym);
    if (std::floor(x + h) == std::floor(x - h) && std::floor(y + h) == std::floor(y - h)) {
      EXPECT_NEAR(gradient.x(), (xp - xm) / (2 * h), 0.2);
      EXPECT_NEAR(gradient.y(), (yp - ym) / (2 * h), 0.2);
    }
  }
}

TEST(ComputeGradients, CentralDifferencesOnAnalyticImage) {
  const GreyImage image = AnalyticImage(64, 48);
  GreyImage gx, gy;
  ComputeGradients(image, &gx, &gy);
  for (int y = 1; y < 47; y += 5) {
    for (int x = 1; x < 63; x += 5) {
      EXPECT_NEAR(gx.at(x, y), AnalyticGradient(x, y).x(), 0.02);
      EXPECT_NEAR(gy.at(x, y), AnalyticGradient(x, y).y(), 0.02);
    }
  }
}

TEST(Pyramid, BoxDownsamplingAndLevelCount) {
  GreyImage image(5, 4);
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 5; ++x) image.at(x, y) = static_cast<float>(x + 10 * y);
  const std::vector<GreyImage> levels = BuildPyramid(image, 3);
  ASSERT_EQ(levels.size(), 3u);
  EXPECT_EQ(levels[1].width(), 2);  // The odd last column is dropped.
  EXPECT_EQ(levels[1].height(), 2);
  EXPECT_FLOAT_EQ(levels[1].at(0, 0), (0 + 1 + 10 + 11) / 4.0f);
  EXPECT_FLOAT_EQ(levels[1].at(1, 1), (22 + 23 + 32 + 33) / 4.0f);
  EXPECT_EQ(levels[2].width(), 1);
  EXPECT_THROW_WITH(BuildPyramid(image, 4), ConfigError, "at most 3 levels");
}

TEST(ImageIo, GreyAndRgbRoundTrips) {
  testing::TempDir dir;
  GreyImage grey(7, 5);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 7; ++x) grey.at(x, y) = static_cast<float>(x * 30 + y);
  WriteGrey(dir.File("g8.png"), grey);
  EXPECT_EQ(ReadGrey(dir.File("g8.png")), grey);
  GreyImage fine = grey;
  fine.at(3, 3) = 100.5f;
  WriteGrey(dir.File("g16.png"), fine, /*sixteen_bit=*/true);
  EXPECT_NEAR(ReadGrey(dir.File("g16.png")).at(3, 3), 100.5f, 255.0f / 65535);

  RgbImage rgb(4, 3);
  rgb.at(1, 2, 0) = 1.0f;
  rgb.at(1, 2, 2) = 0.2f;
  WriteRgb(dir.File("c.png"), rgb);
  const RgbImage back = ReadRgb(dir.File("c.png"));
  EXPECT_FLOAT_EQ(back.at(1, 2, 0), 1.0f);  // Red stays red (no BGR swap).
  EXPECT_NEAR(back.at(1, 2, 2), 0.2f, 0.5f / 255);
  EXPECT_NEAR(ReadGrey(dir.File("c.png")).at(1, 2), 0.299f * 255 + 0.114f * 51, 1.0f);
}

TEST(ImageIo, DepthPngUsesKittiConventionAndPfmIsExact) {
  testing::TempDir dir;
  GreyImage depth(6, 4, 0.0f);
  depth.at(0, 0) = 12.34f;
  depth.at(5, 3) = 80.0f;
  depth.at(2, 1) = -3.0f;   // Invalid: written as 0.
  depth.at(3, 1) = 300.0f;  // Beyond 16-bit range: 0.
  WriteDepthPng(dir.File("d.png"), depth);
  const GreyImage png = ReadDepthPng(dir.File("d.png"));
  EXPECT_NEAR(png.at(0, 0), 12.34f, 1.0f / 512);
  EXPECT_FLOAT_EQ(png.at(5, 3), 80.0f);
  EXPECT_FLOAT_EQ(png.at(2, 1), 0.0f);
  EXPECT_FLOAT_EQ(png.at(3, 1), 0.0f);
  WritePfm(dir.File("d.pfm"), depth);
  EXPECT_EQ(ReadPfm(dir.File("d.pfm")), depth);
  EXPECT_THROW_WITH(ReadDepthPng(dir.File("missing.png")), IoError, "does not exist");
}

TEST(ImageIo, CorruptAndMissingFilesAreClearErrors) {
  testing::TempDir dir;
  EXPECT_THROW_WITH(ReadGrey(dir.File("nothing.png")), IoError, "nothing.png does not exist");
  dir.Write("empty.png", "");
  EXPECT_THROW_WITH(ReadGrey(dir.File("empty.png")), IoError, "is empty");
  dir.Write("corrupt.png", "\x89PNG\r\n\x1a\n this is not really a png");
  EXPECT_THROW_WITH(ReadGrey(dir.File("corrupt.png")), IoError, "corrupt.png is corrupt");
  // A truncated real PNG.
  GreyImage image(64, 64, 7.0f);
  WriteGrey(dir.File("full.png"), image);
  std::ifstream in(dir.File("full.png"), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  dir.Write("truncated.png", bytes.substr(0, bytes.size() / 2));
  EXPECT_THROW_WITH(ReadGrey(dir.File("truncated.png")), IoError, "truncated.png is corrupt");
  dir.Write("bad.pfm", "Pf\n4 4\n-1\nxx");
  EXPECT_THROW_WITH(ReadPfm(dir.File("bad.pfm")), DataError, "file holds 2 bytes");
  // Hostile headers are refused from the file size, before anything is allocated for them.
  dir.Write("huge.pfm", "Pf\n999999 999999\n-1\n" + std::string(64, 'x'));
  EXPECT_THROW_WITH(ReadPfm(dir.File("huge.pfm")), DataError, "claims 999999x999999");
  dir.Write("big.pfm", "Pf\n50000 50000\n-1\n" + std::string(64, 'x'));
  EXPECT_THROW_WITH(ReadPfm(dir.File("big.pfm")), DataError, "claims 50000x50000");
  dir.Write("long.pfm", "Pf\n1 1\n-1\n" + std::string(8, 'x'));  // Extra bytes: not the size it says.
  EXPECT_THROW_WITH(ReadPfm(dir.File("long.pfm")), DataError, "claims 1x1");
  // A PNG whose header claims 100000 x 100000 pixels (the rest of the file is the small image's).
  std::string hostile = bytes;
  const unsigned char size[8] = {0x00, 0x01, 0x86, 0xa0, 0x00, 0x01, 0x86, 0xa0};
  hostile.replace(16, 8, reinterpret_cast<const char*>(size), 8);
  dir.Write("hostile.png", hostile);
  EXPECT_THROW_WITH(ReadGrey(dir.File("hostile.png")), DataError, "claims 100000x100000");
  EXPECT_THROW_WITH(ReadDepthPng(dir.File("hostile.png")), DataError, "claims 100000x100000");
  // Grey as depth: wrong type.
  EXPECT_THROW_WITH(ReadDepthPng(dir.File("full.png")), DataError, "16-bit");
}

TEST(ImageIo, FailedWriteKeepsTheExistingFile) {
  testing::TempDir dir;
  GreyImage image(4, 4, 50.0f);
  WriteGrey(dir.File("keep.png"), image);
  EXPECT_THROW(WriteGrey(dir.File("no_such_folder/x.png"), image), IoError);
  EXPECT_THROW_WITH(WriteGrey(dir.File("keep"), image), IoError, "no file extension");
  EXPECT_EQ(ReadGrey(dir.File("keep.png")), image);
}

}  // namespace
}  // namespace d3vo
