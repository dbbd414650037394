#include "common/euroc.h"

#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"

namespace d3vo {
namespace fs = std::filesystem;

struct EurocSequence::Maps {
  bool identity = false;  // The pair is already rectified and undistorted: images pass through.
  cv::Mat left_x, left_y, right_x, right_y;
};

namespace {

std::vector<double> YamlNumbers(const YAML::Node& node, const std::string& key, size_t count, const std::string& path) {
  const YAML::Node value = node[key];
  D3VO_CHECK_AS(CalibrationError, value && value.IsSequence(),
                path << ": field '" << key << "' is missing or not a list");
  D3VO_CHECK_AS(CalibrationError, value.size() == count,
                path << ": field '" << key << "' has " << value.size() << " values, expected " << count);
  std::vector<double> numbers;
  try {
    for (const auto& v : value) numbers.push_back(v.as<double>());
  } catch (const YAML::Exception&) {
    D3VO_THROW(CalibrationError, path << ": field '" << key << "' holds a non-number");
  }
  return numbers;
}

struct CsvFrames {
  std::vector<long long> timestamps_ns;
  std::vector<std::string> files;
};

CsvFrames ReadCameraCsv(const std::string& camera_folder) {
  const std::string path = (fs::path(camera_folder) / "data.csv").string();
  RequireFile(path, "EuRoC camera list");
  CsvFrames frames;
  int previous_line = 0;
  for (const TextLine& line : ReadTextLines(path)) {
    const std::string text = Trim(line.text);
    if (text.empty() || text[0] == '#') continue;
    const std::vector<std::string> fields = SplitFields(text, ',');
    D3VO_CHECK_AS(
        DataError, fields.size() == 2,
        path << " line " << line.number << ": " << fields.size() << " columns, expected 2 (timestamp [ns], filename)");
    const long long ns = ParseInteger(fields[0], path, line.number, "timestamp [ns]");
    D3VO_CHECK_AS(DataError, frames.timestamps_ns.empty() || ns > frames.timestamps_ns.back(),
                  path << " line " << line.number << ": timestamp " << ns << " is not after line " << previous_line
                       << "; timestamps must strictly increase");
    frames.timestamps_ns.push_back(ns);
    frames.files.push_back((fs::path(camera_folder) / "data" / fields[1]).string());
    previous_line = line.number;
  }
  D3VO_CHECK_AS(DataError, !frames.files.empty(), path << " lists no images");
  return frames;
}

cv::Mat ToCv(const Mat3& m) {
  cv::Mat out(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
  return out;
}

}  // namespace

EurocCameraInfo EurocCameraInfo::Read(const std::string& path) {
  RequireFile(path, "EuRoC sensor file");
  std::string text = ReadTextFile(path);
  // OpenCV-style files start with "%YAML:1.0", which is not a valid YAML directive.
  if (text.rfind("%YAML:", 0) == 0) text = text.substr(std::min(text.find('\n'), text.size()));
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    D3VO_THROW(CalibrationError, path << " is not valid YAML: " << e.what());
  }
  EurocCameraInfo info;
  const YAML::Node t_bs = root["T_BS"];
  D3VO_CHECK_AS(CalibrationError, t_bs && t_bs.IsMap(), path << ": field 'T_BS' is missing");
  const std::vector<double> m = YamlNumbers(t_bs, "data", 16, path);
  Mat4 body_from_cam;
  for (int i = 0; i < 16; ++i) body_from_cam(i / 4, i % 4) = m[i];
  try {
    info.body_from_cam = SE3::FromMatrix(body_from_cam);
  } catch (const DataError& e) {
    D3VO_THROW(CalibrationError, path << ": T_BS is not a rigid transform: " << WithoutLocation(e));
  }
  const std::vector<double> resolution = YamlNumbers(root, "resolution", 2, path);
  info.width = static_cast<int>(resolution[0]);
  info.height = static_cast<int>(resolution[1]);
  const std::vector<double> k = YamlNumbers(root, "intrinsics", 4, path);
  info.fx = k[0];
  info.fy = k[1];
  info.cx = k[2];
  info.cy = k[3];
  D3VO_CHECK_AS(CalibrationError, info.fx > 0 && info.fy > 0,
                path << ": intrinsics have fu=" << info.fx << " fv=" << info.fy << ", expected positive focal lengths");
  D3VO_CHECK_AS(CalibrationError, info.width > 0 && info.height > 0, path << ": resolution must be positive");
  const YAML::Node model = root["distortion_model"];
  const std::string model_name = model ? model.as<std::string>() : "";
  D3VO_CHECK_AS(CalibrationError, model_name == "radial-tangential",
                path << ": distortion_model '" << model_name << "' is not supported (expected radial-tangential)");
  const std::vector<double> d = YamlNumbers(root, "distortion_coefficients", 4, path);
  info.distortion = Vec4(d[0], d[1], d[2], d[3]);
  if (root["rate_hz"]) info.rate_hz = root["rate_hz"].as<double>();
  return info;
}

EurocSequence::EurocSequence(const std::string& folder) : maps_(std::make_unique<Maps>()) {
  RequireDirectory(folder, "EuRoC folder");
  std::error_code ec;
  root_ = fs::path(folder).filename() == "mav0" || !fs::is_directory(fs::path(folder) / "mav0", ec)
              ? folder
              : (fs::path(folder) / "mav0").string();
  const std::string cam0_folder = (fs::path(root_) / "cam0").string();
  const std::string cam1_folder = (fs::path(root_) / "cam1").string();
  RequireDirectory(cam0_folder, "EuRoC camera folder");
  RequireDirectory(cam1_folder, "EuRoC camera folder");
  cam0_ = EurocCameraInfo::Read((fs::path(cam0_folder) / "sensor.yaml").string());
  cam1_ = EurocCameraInfo::Read((fs::path(cam1_folder) / "sensor.yaml").string());
  D3VO_CHECK_AS(CalibrationError, cam0_.width == cam1_.width && cam0_.height == cam1_.height,
                "EuRoC cameras of " << root_ << " have different resolutions");

  // Stereo pairs: frames whose timestamps appear in both lists.
  const CsvFrames left = ReadCameraCsv(cam0_folder);
  const CsvFrames right = ReadCameraCsv(cam1_folder);
  std::map<long long, size_t> right_index;
  for (size_t i = 0; i < right.files.size(); ++i) right_index[right.timestamps_ns[i]] = i;
  for (size_t i = 0; i < left.files.size(); ++i) {
    const auto it = right_index.find(left.timestamps_ns[i]);
    if (it == right_index.end()) continue;
    timestamps_ns_.push_back(left.timestamps_ns[i]);
    left_files_.push_back(left.files[i]);
    right_files_.push_back(right.files[it->second]);
  }
  D3VO_CHECK_AS(DataError, !timestamps_ns_.empty(),
                "EuRoC sequence " << root_ << ": no timestamp appears in both cam0/data.csv and cam1/data.csv");

  // Rectify: p_cam1 = R p_cam0 + T.
  const SE3 cam1_from_cam0 = cam1_.body_from_cam.inverse() * cam0_.body_from_cam;
  const cv::Size size(cam0_.width, cam0_.height);
  const auto camera_matrix = [](const EurocCameraInfo& c) {
    Mat3 k;
    k << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1;
    return ToCv(k);
  };
  const auto distortion = [](const EurocCameraInfo& c) {
    return (cv::Mat_<double>(1, 4) << c.distortion(0), c.distortion(1), c.distortion(2), c.distortion(3));
  };
  const Vec3 t = cam1_from_cam0.translation();
  const bool rectified = cam0_.distortion.isZero(0) && cam1_.distortion.isZero(0) && cam0_.fx == cam1_.fx &&
                         cam0_.fy == cam1_.fy && cam0_.cx == cam1_.cx && cam0_.cy == cam1_.cy &&
                         RotationAngle(cam1_from_cam0.rotation()) < 1e-9 && t.x() < 0 && std::abs(t.y()) < 1e-9 &&
                         std::abs(t.z()) < 1e-9;
  if (rectified) {
    // Ideal pinhole pair (as `d3vo synth` writes): rectification would only resample the images.
    maps_->identity = true;
    rig_ = StereoRig(PinholeCamera(cam0_.fx, cam0_.fy, cam0_.cx, cam0_.cy, cam0_.width, cam0_.height), -t.x());
    cam0_from_rect_ = SE3();
    return;
  }
  D3VO_CHECK_AS(CalibrationError, t.norm() > 1e-6,
                "EuRoC calibration: cam1 sits at the same place as cam0 (baseline "
                    << t.norm() << " m); a stereo pair needs a baseline");
  const cv::Mat k0 = camera_matrix(cam0_), k1 = camera_matrix(cam1_);
  const cv::Mat d0 = distortion(cam0_), d1 = distortion(cam1_);
  const cv::Mat translation = (cv::Mat_<double>(3, 1) << t.x(), t.y(), t.z());
  cv::Mat r1, r2, p1, p2, q;
  try {
    cv::stereoRectify(k0, d0, k1, d1, size, ToCv(cam1_from_cam0.rotation().matrix()), translation, r1, r2, p1, p2, q,
                      cv::CALIB_ZERO_DISPARITY, 0.0, size);
    cv::initUndistortRectifyMap(k0, d0, r1, p1, size, CV_32FC1, maps_->left_x, maps_->left_y);
    cv::initUndistortRectifyMap(k1, d1, r2, p2, size, CV_32FC1, maps_->right_x, maps_->right_y);
  } catch (const cv::Exception& e) {
    D3VO_THROW(CalibrationError, "EuRoC calibration cannot be rectified (" << e.err << ")");
  }
  const double fx = p1.at<double>(0, 0);
  const double baseline = -p2.at<double>(0, 3) / p2.at<double>(0, 0);
  rig_ = StereoRig(
      PinholeCamera(fx, p1.at<double>(1, 1), p1.at<double>(0, 2), p1.at<double>(1, 2), size.width, size.height),
      baseline);
  Mat3 rect_from_cam0;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) rect_from_cam0(r, c) = r1.at<double>(r, c);
  cam0_from_rect_ = SE3(SO3::FromMatrix(rect_from_cam0.transpose()), Vec3::Zero());
}

EurocSequence::~EurocSequence() = default;

double EurocSequence::Timestamp(size_t frame) const {
  CheckFrame(frame);
  return static_cast<double>(timestamps_ns_[frame]) * 1e-9;
}

std::string EurocSequence::ImagePath(size_t frame, Side side) const {
  CheckFrame(frame);
  return side == Side::kLeft ? left_files_[frame] : right_files_[frame];
}

GreyImage EurocSequence::Rectify(const GreyImage& raw, Side side) const {
  CheckImageSize(raw, cam0_.width, cam0_.height, "raw EuRoC image");
  if (maps_->identity) return raw;
  const cv::Mat src(raw.height(), raw.width(), CV_32F, const_cast<float*>(raw.data()));
  GreyImage out(raw.width(), raw.height());
  cv::Mat dst(out.height(), out.width(), CV_32F, out.data());
  const cv::Mat& mx = side == Side::kLeft ? maps_->left_x : maps_->right_x;
  const cv::Mat& my = side == Side::kLeft ? maps_->left_y : maps_->right_y;
  cv::remap(src, dst, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  return out;
}

GreyImage EurocSequence::ReadGrey(size_t frame, Side side) const {
  const std::string path = ImagePath(frame, side);
  const GreyImage raw = ::d3vo::ReadGrey(path);
  CheckImageSize(raw, cam0_.width, cam0_.height, path);
  return Rectify(raw, side);
}

RgbImage EurocSequence::ReadRgb(size_t frame, Side side) const {
  return GreyToRgb(ReadGrey(frame, side), 1.0f / 255.0f);
}

std::optional<Trajectory> EurocSequence::GroundTruth() const {
  if (SyntheticGroundTruth::ExistsIn(root_)) {
    return SyntheticGroundTruth((fs::path(root_) / SyntheticGroundTruth::kFolder).string()).poses();
  }
  const std::string path = (fs::path(root_) / "state_groundtruth_estimate0" / "data.csv").string();
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return std::nullopt;
  const Trajectory body = ReadEurocGroundTruth(path);
  const SE3 body_from_rect = cam0_.body_from_cam * cam0_from_rect_;
  Trajectory cameras;
  size_t k = 0;
  for (size_t i = 0; i < NumFrames(); ++i) {
    const double t = Timestamp(i);
    while (k + 1 < body.size() && body[k + 1].timestamp < t) ++k;
    if (k + 1 >= body.size() || body[k].timestamp > t) continue;
    const double alpha = (t - body[k].timestamp) / (body[k + 1].timestamp - body[k].timestamp);
    cameras.push_back({t, Interpolate(body[k].world_from_cam, body[k + 1].world_from_cam, alpha) * body_from_rect});
  }
  return cameras;
}

}  // namespace d3vo
