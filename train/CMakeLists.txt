# Training DepthNet and PoseNet (infer/ holds the networks and their model file): the training
# data and augmentation, the losses, the trainer with its checkpoints, the model export.
add_library(d3vo_train
  loss.cc
  photometric_error.cc
  warp.cc
  train_data.cc
  trainer.cc
)
target_include_directories(d3vo_train PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_train PUBLIC d3vo_common d3vo_infer OpenMP::OpenMP_CXX PRIVATE ${OpenCV_LIBS})
target_compile_definitions(d3vo_train PRIVATE D3VO_VERSION="${PROJECT_VERSION}")
target_include_directories(d3vo_train SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# Speed of one full training step per part (512x256 and 416x128, batch 4): build/train/train_bench
add_executable(train_bench train_bench.cc)
target_link_libraries(train_bench PRIVATE d3vo_train)
