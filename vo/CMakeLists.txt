# The direct sparse odometry engine. Uses common and Ceres; never libtorch headers.
add_library(d3vo_vo STATIC
  coarse_tracker.cc
  frame.cc
  photometric.cc
  pixel_selector.cc
)
target_include_directories(d3vo_vo PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_vo PUBLIC d3vo_common Ceres::ceres)
