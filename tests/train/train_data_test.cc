// The training data (train/train_data.h): sample sizes, flips as swapped stereo roles, the
// disparity offset, batches as a function of seed and step alone.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <vector>

#include "common/dataset.h"
#include "common/error.h"
#include "tests/test_util.h"
#include "tests/train/fixtures.h"
#include "train/train_data.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

// ---------------------------------------------------------------- training data and the loss on real samples

TEST(TrainData, SamplesHaveTheTrainingSizeAndFlipsSwapTheStereoRoles) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 8);
  const TrainingSet set(drive, TinyData());
  EXPECT_EQ(set.train_items().size() + set.val_items().size(), 6u);  // Frames 1..6 have both neighbours.
  const TrainingSample plain = set.Load(set.train_items()[0], std::nullopt);
  EXPECT_EQ(plain.target.width(), 128);
  EXPECT_EQ(plain.target.height(), 64);
  EXPECT_FALSE(plain.flipped);
  EXPECT_NEAR(plain.baseline, set.dataset(0).Rig().baseline(), 1e-12);
  const StereoRig rig = set.dataset(0).Rig();
  const PinholeCamera& cam = rig.left();
  EXPECT_NEAR(plain.intrinsics[0], cam.fx() * 128.0 / 192.0, 1e-9);
  // Find a seed that flips: the target is then the mirrored right image, the stereo image the
  // mirrored left one, and the partner stays at +baseline.
  for (uint64_t seed = 1; seed < 64; ++seed) {
    const TrainingSample s = set.Load(set.train_items()[0], seed);
    if (!s.flipped) continue;
    EXPECT_NEAR(s.baseline, plain.baseline, 1e-12);
    EXPECT_NEAR(s.intrinsics[2], 127 - plain.intrinsics[2], 1e-9);
    TrainDataOptions no_jitter = TinyData();
    no_jitter.colour_jitter = 0;
    const TrainingSet plain_set(drive, no_jitter);
    const TrainingSample f = plain_set.Load(plain_set.train_items()[0], seed);
    ASSERT_TRUE(f.flipped);
    EXPECT_FLOAT_EQ(f.target.at(0, 10, 1), plain.stereo.at(127, 10, 1));
    EXPECT_FLOAT_EQ(f.stereo.at(5, 20, 0), plain.target.at(122, 20, 0));
    return;
  }
  ADD_FAILURE() << "no seed flipped";
}

TEST(TrainData, ADisparityOffsetShiftsTheRightImagesAndTheirPrincipalPoint) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 8);
  TrainDataOptions o = TinyData();
  o.width = 192;  // The dataset's own size: no resize between the shift and the sample.
  o.height = 96;
  o.colour_jitter = 0;
  o.estimate_disparity_offset = false;
  const TrainingSet plain_set(drive, o);
  o.disparity_offset = 1.0;
  const TrainingSet shifted_set(drive, o);
  EXPECT_EQ(shifted_set.disparity_offset(0), 1.0);
  const TrainingItem item = plain_set.train_items()[0];
  const TrainingSample plain = plain_set.Load(item, std::nullopt), shifted = shifted_set.Load(item, std::nullopt);
  // The left target is as read; the right image (the stereo partner) a pixel to the left.
  for (int y = 0; y < 96; y += 9) {
    for (int x = 0; x + 1 < 192; x += 7) {
      ASSERT_FLOAT_EQ(shifted.target.at(x, y, 1), plain.target.at(x, y, 1));
      ASSERT_NEAR(shifted.stereo.at(x, y, 1), plain.stereo.at(x + 1, y, 1), 1e-5) << x << ", " << y;
    }
  }
  EXPECT_EQ(shifted.intrinsics, plain.intrinsics);
  // A flipped sample's target is the (shifted, mirrored) right image: its principal point moved too.
  for (uint64_t seed = 1; seed < 64; ++seed) {
    const TrainingSample f = shifted_set.Load(item, seed), g = plain_set.Load(item, seed);
    if (!f.flipped) continue;
    EXPECT_NEAR(f.intrinsics[2], g.intrinsics[2] + 1.0, 1e-9);  // Mirrored: cx - 1 becomes 191 - cx + 1.
    return;
  }
  ADD_FAILURE() << "no seed flipped";
}

TEST(TrainData, BatchesDependOnlyOnSeedAndStep) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 12);
  const TrainingSet set(drive, TinyData());
  BatchLoader from_start(set, 2, 7, 0), from_three(set, 2, 7, 3);
  std::vector<std::vector<TrainingSample>> batches;
  for (int i = 0; i < 5; ++i) batches.push_back(from_start.Next());
  for (int i = 3; i < 5; ++i) {
    const std::vector<TrainingSample> b = from_three.Next();
    ASSERT_EQ(b.size(), 2u);
    for (size_t j = 0; j < 2; ++j) {
      EXPECT_EQ(b[j].item, batches[i][j].item);
      EXPECT_TRUE(b[j].target == batches[i][j].target) << "step " << i;
    }
  }
}

// One batch of rendered samples on the CPU, float.

}  // namespace
}  // namespace d3vo
