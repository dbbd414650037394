# Everything that includes libtorch headers lives here or in infer/ (slow to compile: keep few files).
add_library(d3vo_train
  torch_runtime.cc
)
target_include_directories(d3vo_train PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_train PUBLIC d3vo_common ${TORCH_LIBRARIES})
