# Everything that includes libtorch headers lives here or in infer/ (slow to compile: keep few files).
add_library(d3vo_train
  loss.cc
  networks.cc
  torch_runtime.cc
  train_data.cc
  trainer.cc
)
target_include_directories(d3vo_train PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_train PUBLIC d3vo_common ${TORCH_LIBRARIES} PRIVATE ${OpenCV_LIBS})
target_compile_definitions(d3vo_train PRIVATE D3VO_VERSION="${PROJECT_VERSION}")
target_include_directories(d3vo_train SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
