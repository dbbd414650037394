# The direct sparse odometry engine. Uses common; never libtorch headers (Ceres only in its tests,
# as an independent reference solver).
add_library(d3vo_vo STATIC
  coarse_tracker.cc
  schur_system.cc
  system.cc
  window.cc
  window_terms.cc
  frame.cc
  photometric.cc
  pixel_selector.cc
  immature_point.cc
  step_check.cc
  virtual_stereo.cc
)
target_include_directories(d3vo_vo PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_vo PUBLIC d3vo_common)
