# Training DepthNet and PoseNet (infer/ holds the networks and their model file): the training
# data and augmentation, the losses, the trainer with its checkpoints, data-parallel training over
# processes and machines (c10d), the model export.
add_library(d3vo_train
  distributed.cc
  loss.cc
  photometric_error.cc
  warp.cc
  train_data.cc
  trainer.cc
)
target_include_directories(d3vo_train PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_train PUBLIC d3vo_common d3vo_infer OpenMP::OpenMP_CXX PRIVATE ${OpenCV_LIBS})
target_compile_definitions(d3vo_train PRIVATE D3VO_VERSION="${PROJECT_VERSION}")
# Data-parallel training: c10d's Gloo on CPU (Debian's libtorch has it; its headers need gloo's:
# libgloo-dev), NCCL when the libtorch given (-DTorch_DIR=...) is a CUDA one.
find_path(GLOO_INCLUDE_DIR gloo/algorithm.h)
if(NOT GLOO_INCLUDE_DIR)
  message(FATAL_ERROR "gloo's headers (gloo/algorithm.h) are missing: apt-get install libgloo-dev")
endif()
target_include_directories(d3vo_train SYSTEM PRIVATE ${GLOO_INCLUDE_DIR})
if(TORCH_CUDA_LIBRARIES)
  target_compile_definitions(d3vo_train PRIVATE D3VO_WITH_NCCL=1)
endif()
target_include_directories(d3vo_train SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# Speed of one full training step per part (512x256 and 416x128, batch 4): build/train/train_bench
add_executable(train_bench train_bench.cc)
target_link_libraries(train_bench PRIVATE d3vo_train)
