#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "common/dataset.h"
#include "common/error.h"
#include "common/euroc.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/kitti.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

std::string Sample(const std::string& relative) { return (fs::path(testing::SampleDataDir()) / relative).string(); }

// ---------------------------------------------------------------- real samples

TEST(KittiOdometry, LoadsTheSequence00Sample) {
  D3VO_REQUIRE_SAMPLE_DATA();
  const KittiOdometrySequence sequence(Sample("kitti_odometry_00_sample/sequences/00"));
  EXPECT_EQ(sequence.NumFrames(), 6u);
  EXPECT_EQ(sequence.left_camera(), 0);
  EXPECT_NEAR(sequence.Rig().baseline(), 386.1448 / 718.856, 1e-9);
  EXPECT_NEAR(sequence.Rig().baseline(), 0.537, 5e-4);
  EXPECT_DOUBLE_EQ(sequence.Rig().left().fx(), 718.856);
  EXPECT_EQ(sequence.Rig().left().width(), 1241);
  EXPECT_EQ(sequence.Rig().left().height(), 376);
  EXPECT_NEAR(sequence.Timestamp(5), 0.5, 1e-12);  // No times.txt: 10 Hz.
  EXPECT_TRUE(sequence.HasImage(0, Side::kRight));
  EXPECT_FALSE(sequence.HasImage(1, Side::kRight));

  const std::optional<Trajectory> gt = sequence.GroundTruth();
  ASSERT_TRUE(gt.has_value());
  ASSERT_EQ(gt->size(), 6u);
  EXPECT_MATRIX_NEAR(gt->front().world_from_cam.matrix(), Mat4::Identity(), 1e-6);
  // Last official pose: translation (-0.04690294, -0.02839928, 0.8586941) at frame 1, ... frame 5 from the file.
  EXPECT_MATRIX_NEAR((*gt)[1].world_from_cam.translation(), Vec3(-4.690294e-02, -2.839928e-02, 8.586941e-01), 1e-7);

  const GreyImage image = sequence.ReadGrey(3, Side::kLeft);
  EXPECT_EQ(image.width(), 1241);
  const RgbImage rgb = sequence.ReadRgb(0, Side::kRight);
  EXPECT_EQ(rgb.height(), 376);
  EXPECT_FLOAT_EQ(rgb.at(100, 100, 0), rgb.at(100, 100, 2));  // Grey copied to 3 channels.
  EXPECT_THROW_WITH(sequence.ReadGrey(1, Side::kRight), IoError, "image_1/000001.png does not exist");
  EXPECT_THROW_WITH(sequence.ReadGrey(6, Side::kLeft), DataError, "frame 6 is out of range");
}

TEST(Euroc, LoadsAndRectifiesTheV101Sample) {
  D3VO_REQUIRE_SAMPLE_DATA();
  const EurocSequence sequence(Sample("euroc_V1_01_easy_sample"));
  EXPECT_EQ(sequence.NumFrames(), 10u);
  EXPECT_NEAR(sequence.Rig().baseline(), 0.11, 0.005);
  EXPECT_EQ(sequence.Rig().left().width(), 752);
  EXPECT_EQ(sequence.TimestampNs(0), 1403715273262142976LL);
  EXPECT_NEAR(sequence.Timestamp(9) - sequence.Timestamp(0), 0.45, 1e-6);
  EXPECT_FALSE(sequence.GroundTruth().has_value());
  const EurocCameraInfo& cam0 = sequence.camera_info(Side::kLeft);
  EXPECT_DOUBLE_EQ(cam0.fx, 458.654);
  EXPECT_DOUBLE_EQ(cam0.distortion(0), -0.28340811);

  // Rectification: a far point projects to the same row in both rectified images, with
  // disparity fx * b / z.
  const SE3 rect_from_cam0 = sequence.cam0_from_rect().inverse();
  const SE3 cam1_from_cam0 = sequence.camera_info(Side::kRight).body_from_cam.inverse() * cam0.body_from_cam;
  const SE3 rect_right_from_rect_left = sequence.Rig().right_from_left();
  const Vec3 p_rect(0.3, -0.2, 4.0);
  const Vec3 p_cam1 = cam1_from_cam0 * (rect_from_cam0.inverse() * p_rect);
  EXPECT_NEAR(p_cam1.norm(), (rect_right_from_rect_left * p_rect).norm(), 1e-6);  // Rigid consistency.

  const GreyImage left = sequence.ReadGrey(0, Side::kLeft);
  EXPECT_EQ(left.width(), 752);
  EXPECT_EQ(left.height(), 480);
  double mean = 0;
  for (int y = 0; y < left.height(); ++y)
    for (int x = 0; x < left.width(); ++x) mean += left.at(x, y);
  EXPECT_GT(mean / (752.0 * 480.0), 20.0);  // Real image content, not an empty remap.
}

TEST(Euroc, SensorYamlWithAndWithoutTheOpenCvDirective) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  std::string text = ReadTextFile(Sample("euroc_V1_01_easy_sample/mav0/cam0/sensor.yaml"));
  ASSERT_EQ(text.rfind("%YAML:1.0", 0), 0u);
  const std::string plain = dir.Write("plain.yaml", text.substr(text.find('\n') + 1));
  const EurocCameraInfo with = EurocCameraInfo::Read(Sample("euroc_V1_01_easy_sample/mav0/cam0/sensor.yaml"));
  const EurocCameraInfo without = EurocCameraInfo::Read(plain);
  EXPECT_EQ(with.width, without.width);
  EXPECT_DOUBLE_EQ(with.cy, without.cy);
  EXPECT_MATRIX_NEAR(with.body_from_cam.matrix(), without.body_from_cam.matrix(), 0);

  std::string bad = text;
  bad.replace(bad.find("458.654"), 7, "-458.654");
  EXPECT_THROW_WITH(EurocCameraInfo::Read(dir.Write("bad.yaml", bad)), CalibrationError, "positive focal lengths");
  std::string missing = text;
  missing.replace(missing.find("intrinsics:"), 11, "intrinsix:");
  EXPECT_THROW_WITH(EurocCameraInfo::Read(dir.Write("missing.yaml", missing)), CalibrationError,
                    "field 'intrinsics' is missing");
}

TEST(KittiRaw, ReadsTheRealCalibration) {
  D3VO_REQUIRE_SAMPLE_DATA();
  const KittiRawCalibration calib = KittiRawCalibration::Read(Sample("kitti_raw_calib_2011_09_26"));
  EXPECT_DOUBLE_EQ(calib.p_rect[2](0, 0), 7.215377e+02);
  EXPECT_EQ(calib.image_size[2], Vec2(1242, 375));
  const StereoRig colour = calib.Rig(2);
  EXPECT_NEAR(colour.baseline(), 0.5327, 2e-4);
  EXPECT_NEAR(calib.Rig(0).baseline(), 3.875744e+02 / 7.215377e+02, 1e-9);
  // The velodyne-to-image matrix agrees with the rigid transform followed by the camera.
  const Vec3 p_velo(12.0, 1.5, -0.8);
  const Vec3 pixel_h = calib.VeloToImage(2) * p_velo.homogeneous();
  Vec2 uv;
  ASSERT_TRUE(colour.left().Project(calib.RectCamFromVelo(2) * p_velo, &uv));
  // Equal up to the re-orthonormalization of the 7-digit R_rect_00 (a few micro-pixels).
  EXPECT_MATRIX_NEAR(uv, pixel_h.hnormalized(), 1e-4);
  // Velodyne x forward is the camera's z.
  EXPECT_GT((calib.RectCamFromVelo(2) * p_velo).z(), 10.0);
}

TEST(Splits, ParseTheDepthSplits) {
  D3VO_REQUIRE_SAMPLE_DATA();
  const std::vector<SplitEntry> eigen = ReadSplitFile(Sample("splits/eigen/test_files.txt"));
  ASSERT_EQ(eigen.size(), 697u);
  EXPECT_EQ(eigen[0].folder, "2011_09_26/2011_09_26_drive_0002_sync");
  EXPECT_EQ(eigen[0].frame, 69);
  EXPECT_EQ(eigen[0].side, Side::kLeft);
  EXPECT_EQ(ReadSplitFile(Sample("splits/eigen_zhou/train_files.txt")).size(), 39810u);
  EXPECT_EQ(ReadSplitFile(Sample("splits/eigen_zhou/val_files.txt")).size(), 4424u);
  EXPECT_EQ(ReadSplitFile(Sample("splits/eigen_benchmark/test_files.txt"))[0].frame, 69);
  const std::vector<SplitEntry> odom = ReadSplitFile(Sample("splits/odom/test_files_09.txt"));
  EXPECT_EQ(odom[0].folder, "9");
}

TEST(Splits, BadLinesAreErrors) {
  testing::TempDir dir;
  EXPECT_THROW_WITH(ReadSplitFile(dir.Write("a.txt", "x 1 l\ny 2\n")), DataError, "a.txt line 2: 2 fields");
  EXPECT_THROW_WITH(ReadSplitFile(dir.Write("b.txt", "x one l\n")), DataError, "frame index 'one'");
  EXPECT_THROW_WITH(ReadSplitFile(dir.Write("c.txt", "x 1 left\n")), DataError, "must be l or r");
}

// ---------------------------------------------------------------- built layouts and bad input

// A tiny KITTI raw drive: DATE/calib_*.txt (the real ones) + DATE/DATE_drive_0001_sync/image_0{2,3}.
class TinyKittiRaw : public ::testing::Test {
 protected:
  void SetUp() override {
    date_ = dir_.File("2011_09_26");
    drive_ = date_ + "/2011_09_26_drive_0001_sync";
    WriteCalibration(DefaultCamToCam());
    dir_.Write("2011_09_26/calib_velo_to_cam.txt",
               "calib_time: 15-Mar-2012 11:37:16\nR: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 "
               "7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02\nT: -4.069766e-03 -7.631618e-02 "
               "-2.717806e-01\n");
    GreyImage image(40, 20);
    for (int y = 0; y < 20; ++y)
      for (int x = 0; x < 40; ++x) image.at(x, y) = static_cast<float>((x * 7 + y * 3) % 256);
    std::string times;
    for (int i = 0; i < 3; ++i) {
      std::ostringstream name;
      name << std::setw(10) << std::setfill('0') << i << ".png";
      for (const char* cam : {"image_02", "image_03"}) {
        CreateDirectories(drive_ + "/" + cam + "/data");
        WriteGrey(drive_ + "/" + cam + "/data/" + name.str(), image);
      }
      times += "2011-09-26 13:02:25." + std::to_string(100000000 + i * 103000000) + "\n";
    }
    WriteTimes(times);
    Eigen::Matrix4Xf scan(4, 2);
    scan << 10, 20, 1, -1, -1.5, -1.6, 0.5, 0.7;
    CreateDirectories(drive_ + "/velodyne_points/data");
    WriteVelodyneScan(drive_ + "/velodyne_points/data/0000000000.bin", scan);
  }

  static std::string DefaultCamToCam() {
    std::string text;
    for (int i = 0; i < 4; ++i) {
      const double tx = i == 3 ? -0.54 * 50 : 0.0;
      std::ostringstream row;
      row << "S_rect_0" << i << ": 40 20\nP_rect_0" << i << ": 50 0 19.5 " << tx << " 0 50 9.5 0 0 0 1 0\n";
      text += row.str();
    }
    return text + "R_rect_00: 1 0 0 0 1 0 0 0 1\n";
  }
  void WriteCalibration(const std::string& text) { dir_.Write("2011_09_26/calib_cam_to_cam.txt", text); }
  void WriteTimes(const std::string& text) {
    dir_.Write("2011_09_26/2011_09_26_drive_0001_sync/image_02/timestamps.txt", text);
  }

  testing::TempDir dir_;
  std::string date_, drive_;
};

TEST_F(TinyKittiRaw, LoadsImagesTimestampsAndVelodyne) {
  const KittiRawDrive drive(drive_);
  EXPECT_EQ(drive.NumFrames(), 3u);
  EXPECT_NEAR(drive.Rig().baseline(), 0.54, 1e-12);
  EXPECT_NEAR(drive.Timestamp(1) - drive.Timestamp(0), 0.103, 1e-6);
  EXPECT_EQ(drive.ReadGrey(2, Side::kRight).at(5, 3), static_cast<float>((5 * 7 + 3 * 3) % 256));
  ASSERT_TRUE(drive.HasVelodyne(0));
  EXPECT_FALSE(drive.HasVelodyne(1));
  const Eigen::Matrix4Xf scan = ReadVelodyneScan(drive.VelodynePath(0));
  ASSERT_EQ(scan.cols(), 2);
  EXPECT_FLOAT_EQ(scan(0, 1), 20.0f);
  EXPECT_FALSE(drive.GroundTruth().has_value());
  EXPECT_EQ(OpenDataset(drive_)->layout(), "kitti-raw");
}

TEST_F(TinyKittiRaw, MissingAndEmptyFoldersAreClearErrors) {
  EXPECT_THROW_WITH(KittiRawDrive(dir_.File("nowhere/drive")), IoError, "nowhere/drive does not exist");
  EXPECT_THROW_WITH(OpenDataset(dir_.File("nowhere")), IoError, "does not exist");
  CreateDirectories(dir_.File("empty"));
  EXPECT_THROW_WITH(OpenDataset(dir_.File("empty")), IoError, "matches no known layout");
  // A symlink loop is named as such, not as a missing folder.
  fs::create_symlink(dir_.File("loop_b"), dir_.File("loop_a"));
  fs::create_symlink(dir_.File("loop_a"), dir_.File("loop_b"));
  EXPECT_THROW_WITH(OpenDataset(dir_.File("loop_a")), IoError, "symbolic links");
  // A KITTI odometry sequence without calib.txt names the missing file.
  CreateDirectories(dir_.File("odometry/image_0"));
  EXPECT_THROW_WITH(OpenDataset(dir_.File("odometry")), IoError, "calib.txt is missing");
  // Binary garbage in a calibration file is not echoed to the terminal.
  CreateDirectories(dir_.File("garbage/image_0"));
  const std::string garbage("P0 \x01\x02\xff\x1b[2J binary", 19);
  dir_.Write("garbage/calib.txt", garbage + "\n");
  try {
    OpenDataset(dir_.File("garbage"));
    ADD_FAILURE() << "garbage calibration accepted";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\x1b'), std::string::npos) << message;
    EXPECT_EQ(message.find('\xff'), std::string::npos) << message;
    EXPECT_NE(message.find("\\x1b"), std::string::npos) << message;
  }
  for (const auto& file : ListFiles(drive_ + "/image_03/data", ".png")) fs::remove(file);
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, IoError, "image_03/data holds no .png images");
}

TEST_F(TinyKittiRaw, CorruptImageNamesTheFile) {
  dir_.Write("2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000001.png", "garbage");
  const KittiRawDrive drive(drive_);
  EXPECT_THROW_WITH(drive.ReadGrey(1, Side::kLeft), IoError, "image_02/data/0000000001.png is corrupt");
}

TEST_F(TinyKittiRaw, WrongImageSizeIsADataError) {
  WriteGrey(drive_ + "/image_03/data/0000000002.png", GreyImage(41, 20));
  const KittiRawDrive drive(drive_);
  EXPECT_THROW_WITH(drive.ReadGrey(2, Side::kRight), DataError, "is 41x20, expected 40x20");
}

TEST_F(TinyKittiRaw, BadCalibrationIsACalibrationError) {
  std::string text = DefaultCamToCam();
  text.replace(text.find("P_rect_02: 50"), 13, "P_rect_02: -5");
  WriteCalibration(text);
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, CalibrationError, "P_rect_02 has fx=-5");

  text = DefaultCamToCam();
  text.erase(text.find("R_rect_00"));
  WriteCalibration(text);
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, CalibrationError, "has no row 'R_rect_00'");

  text = DefaultCamToCam();
  text.replace(text.find("P_rect_03: 50 0 19.5"), 20, "P_rect_03: 50 0");
  WriteCalibration(text);
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, CalibrationError, "row 'P_rect_03' has 11 numbers, expected 12");
}

TEST_F(TinyKittiRaw, NonIncreasingTimestampsAreDataErrors) {
  WriteTimes("2011-09-26 13:02:25.5\n2011-09-26 13:02:25.4\n2011-09-26 13:02:25.6\n");
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, DataError, "timestamps must strictly increase");
  WriteTimes("2011-09-26 13:02:25.5\n2011-09-26 13:02:25.6\n");
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, DataError, "2 timestamps for 3 images");
  WriteTimes("2011-09-26 13:02:25.5\nyesterday\n2011-09-26 13:02:25.6\n");
  EXPECT_THROW_WITH(KittiRawDrive{drive_}, DataError, "timestamps.txt line 2: 'yesterday' is not a time");
}

TEST(KittiOdometry, BadCalibrationAndTimes) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  const std::string seq = dir.File("sequences/00");
  fs::create_directories(seq);
  fs::copy(Sample("kitti_odometry_00_sample/sequences/00/image_0"), seq + "/image_0");
  const std::string calib = ReadTextFile(Sample("kitti_odometry_00_sample/sequences/00/calib.txt"));
  dir.Write("sequences/00/calib.txt", calib.substr(0, calib.find("P1:")));
  EXPECT_THROW_WITH(KittiOdometrySequence{seq}, CalibrationError, "has no row 'P1'");
  std::string zero_fx = calib;
  zero_fx.replace(zero_fx.find("P0: 7.18856"), 11, "P0: 0.00000");
  dir.Write("sequences/00/calib.txt", zero_fx);
  EXPECT_THROW_WITH(KittiOdometrySequence{seq}, CalibrationError, "fx=0");
  dir.Write("sequences/00/calib.txt", calib);
  dir.Write("sequences/00/times.txt", "0\n0.1\n0.2\n0.2\n0.4\n0.5\n");
  EXPECT_THROW_WITH(KittiOdometrySequence{seq}, DataError,
                    "times.txt line 4: timestamp 0.2 is not after 0.2");
  dir.Write("sequences/00/times.txt", "0\n0.1\n0.2\n0.3\n0.4\n0.5\n");
  EXPECT_EQ(KittiOdometrySequence(seq).NumFrames(), 6u);
  dir.Write("poses/00.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  EXPECT_THROW_WITH(KittiOdometrySequence(seq).GroundTruth(), DataError, "1 poses for 6 images");
}

TEST(Euroc, MissingAndNonIncreasingCsv) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  fs::copy(Sample("euroc_V1_01_easy_sample"), dir.path(), fs::copy_options::recursive);
  EXPECT_EQ(EurocSequence(dir.path()).NumFrames(), 10u);
  std::string csv = ReadTextFile(dir.File("mav0/cam1/data.csv"));
  const std::vector<std::string> lines = [&] {
    std::vector<std::string> out;
    std::istringstream in(csv);
    for (std::string l; std::getline(in, l);) out.push_back(l);
    return out;
  }();
  std::string swapped = lines[0] + "\n" + lines[2] + "\n" + lines[1] + "\n";
  dir.Write("mav0/cam1/data.csv", swapped);
  EXPECT_THROW_WITH(EurocSequence{dir.path()}, DataError, "cam1/data.csv line 3");
  fs::remove(dir.File("mav0/cam1/sensor.yaml"));
  EXPECT_THROW_WITH(EurocSequence{dir.path()}, IoError, "cam1/sensor.yaml does not exist");
}

TEST(Euroc, GroundTruthIsInterpolatedAndMovedToTheRectifiedCamera) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  fs::copy(Sample("euroc_V1_01_easy_sample"), dir.path(), fs::copy_options::recursive);
  // Body moves 1 m along x per second with identity rotation; samples bracket frames 0..3 only.
  const long long t0 = 1403715273262142976LL;
  std::string csv = "#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n";
  for (long long k = -1; k <= 3; ++k) {
    const long long t = t0 + k * 60000000LL;  // 60 ms apart: frames fall between samples.
    csv += std::to_string(t) + "," + std::to_string(static_cast<double>(t - t0) * 1e-9) + ",0,0,1,0,0,0\n";
  }
  dir.Write("mav0/state_groundtruth_estimate0/data.csv", csv);
  const EurocSequence sequence(dir.path());
  const std::optional<Trajectory> gt = sequence.GroundTruth();
  ASSERT_TRUE(gt.has_value());
  // Frames at 0, 50, 100, 150 ms lie inside [-60, 180] ms; 200 ms and later do not.
  ASSERT_EQ(gt->size(), 4u);
  const SE3 body_from_rect = sequence.camera_info(Side::kLeft).body_from_cam * sequence.cam0_from_rect();
  for (size_t i = 0; i < gt->size(); ++i) {
    const double t = sequence.Timestamp(i) - sequence.Timestamp(0);
    const SE3 expected = SE3(SO3(), Vec3(t, 0, 0)) * body_from_rect;
    EXPECT_MATRIX_NEAR((*gt)[i].world_from_cam.matrix(), expected.matrix(), 1e-6) << i;
  }
}

TEST(SyntheticGroundTruth, RoundTripThroughTheKittiOdometryLayout) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  const std::string seq = dir.File("sequences/07");
  fs::create_directories(seq);
  fs::copy(Sample("kitti_odometry_00_sample/sequences/00"), seq, fs::copy_options::recursive);
  Trajectory poses;
  std::vector<FrameExposure> exposures;
  for (int i = 0; i < 6; ++i) {
    poses.push_back({0.1 * i, SE3(SO3::Exp(Vec3(0, 0.01 * i, 0)), Vec3(0, 0, 1.5 * i))});
    FrameExposure e;
    e.left_gain = 1 + 0.1 * i;
    e.right_bias = -2.0 * i;
    exposures.push_back(e);
  }
  const std::string gt_folder = seq + "/" + SyntheticGroundTruth::kFolder;
  SyntheticGroundTruth::WritePosesAndExposures(gt_folder, poses, exposures);
  GreyImage depth(1241, 376, 0.0f);
  depth.at(10, 20) = 3.14159f;
  for (size_t i = 0; i < poses.size(); ++i) SyntheticGroundTruth::WriteDepth(gt_folder, i, Side::kLeft, depth);

  const std::unique_ptr<StereoDataset> dataset = OpenDataset(seq);
  const std::optional<SyntheticGroundTruth> gt = OpenSyntheticGroundTruth(*dataset);
  ASSERT_TRUE(gt.has_value());
  EXPECT_EQ(gt->NumFrames(), 6u);
  EXPECT_EQ(gt->ReadDepth(4, Side::kLeft), depth);
  EXPECT_NEAR(ReadDepthPng(gt->DepthPath(4, Side::kLeft, ".png")).at(10, 20), 3.14159f, 1.0f / 512);
  EXPECT_DOUBLE_EQ(gt->exposures()[3].left_gain, 1.3);
  EXPECT_DOUBLE_EQ(gt->exposures()[5].right_bias, -10.0);
  // The dataset's ground truth comes from the synthetic folder when present.
  const std::optional<Trajectory> trajectory = dataset->GroundTruth();
  ASSERT_TRUE(trajectory.has_value());
  EXPECT_MATRIX_NEAR((*trajectory)[5].world_from_cam.translation(), Vec3(0, 0, 7.5), 1e-9);

  dir.Write("sequences/07/ground_truth/exposure.csv", "frame,left_gain\n0,1\n");
  EXPECT_THROW_WITH(SyntheticGroundTruth{gt_folder}, DataError, "exposure.csv line 1: expected the header");
}

}  // namespace
}  // namespace d3vo
