# The networks and what runs them: DepthNet and PoseNet, the model file (load, save, metadata), the
# inference graphs (oneDNN) and modes, the torch runtime settings, DepthModel (depth, right depth,
# uncertainty and PoseNet's pair prediction; over image lists in batches), and the depth evaluation
# (the metrics against ground truth: `d3vo eval-depth`). Training (train/) builds on these; nothing
# here knows of it. Everything that includes libtorch headers lives here or in train/ (slow to
# compile: keep few files).
add_library(d3vo_infer
  depth_evaluation.cc
  depth_model.cc
  image_batches.cc
  model_file.cc
  networks.cc
  onednn_chain.cc
  onednn_depth.cc
  torch_runtime.cc
)
target_include_directories(d3vo_infer PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_infer PUBLIC d3vo_common ${TORCH_LIBRARIES} OpenMP::OpenMP_CXX)
target_include_directories(d3vo_infer SYSTEM PRIVATE ${DNNL_INCLUDE_DIR})
target_link_libraries(d3vo_infer PRIVATE ${DNNL_LIBRARY})

# DepthNet and PoseNet inference time at 512x256 and 416x128: build/infer/infer_bench
add_executable(infer_bench infer_bench.cc)
target_link_libraries(infer_bench PRIVATE d3vo_infer)
