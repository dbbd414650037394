# The direct sparse odometry engine. Uses common; never libtorch headers (Ceres only in its tests,
# as an independent reference solver).
add_library(d3vo_vo STATIC
  coarse_tracker.cc
  schur_system.cc
  frontend.cc
  keyframe_policy.cc
  mapper.cc
  options.cc
  report.cc
  system.cc
  window.cc
  factors/factor.cc
  factors/photometric_factor.cc
  factors/virtual_stereo_factor.cc
  factors/pose_factors.cc
  factors/depth_priors.cc
  factors/frame_priors.cc
  factors/marginalization_prior.cc
  frame.cc
  photometric.cc
  pixel_selector.cc
  immature_point.cc
  step_check.cc
  virtual_stereo.cc
)
target_include_directories(d3vo_vo PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_vo PUBLIC d3vo_common)
