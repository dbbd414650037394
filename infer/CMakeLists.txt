# A model file at run time: depth / right depth / uncertainty maps and PoseNet's pair prediction,
# and the torch implementation of the VO's predictor interface (vo/predictor.h).
add_library(d3vo_infer
  depth_model.cc
)
target_include_directories(d3vo_infer PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_infer PUBLIC d3vo_common d3vo_train)

# DepthNet and PoseNet inference time at 512x256 and 416x128: build/infer/infer_bench
add_executable(infer_bench infer_bench.cc)
target_link_libraries(infer_bench PRIVATE d3vo_infer)
