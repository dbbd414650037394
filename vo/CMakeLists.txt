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
  oracle_predictor.cc
  virtual_stereo.cc
)
target_include_directories(d3vo_vo PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_vo PUBLIC d3vo_common)

# Front-end speed (ms per tracked frame at 512x256 and 640x480, 2000 points): build/vo/vo_bench
if(benchmark_FOUND)
  add_executable(vo_bench vo_bench.cc)
  target_link_libraries(vo_bench PRIVATE d3vo_vo d3vo_synth benchmark::benchmark ${OpenCV_LIBS})
  target_include_directories(vo_bench SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
