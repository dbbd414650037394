add_library(d3vo_common
  alignment.cc
  camera.cc
  colour_maps.cc
  config.cc
  dataset.cc
  depth_metrics.cc
  prediction_quality.cc
  euroc.cc
  kitti.cc
  kitti_depth.cc
  error.cc
  files.cc
  image.cc
  image_io.cc
  interrupt.cc
  lie.cc
  logging.cc
  png_decode.cc
  stereo_matching.cc
  trajectory.cc
  zip_check.cc
)
target_include_directories(d3vo_common PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_common
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE ${OpenCV_LIBS} ${D3VO_YAML_TARGET} ${DEFLATE_LIBRARY})
target_include_directories(d3vo_common SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS} ${DEFLATE_INCLUDE_DIR})
