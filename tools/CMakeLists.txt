add_subdirectory(synth)

# Evaluation and plotting: no libtorch, so their tests build and start fast.
add_library(d3vo_eval STATIC
  odometry_metrics.cc
  plot.cc
  report.cc
)
target_include_directories(d3vo_eval PUBLIC ${D3VO_ROOT})
target_include_directories(d3vo_eval SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(d3vo_eval PUBLIC d3vo_common PRIVATE ${OpenCV_LIBS})

add_library(d3vo_tools STATIC
  bench_command.cc
  command.cc
  commands.cc
  demo_command.cc
  eval_depth_command.cc
  eval_odom_command.cc
  infer_command.cc
  info_command.cc
  launch.cc
  report_command.cc
  synth_command.cc
  train_command.cc
  vo_command.cc
)
target_include_directories(d3vo_tools PUBLIC ${D3VO_ROOT})
target_compile_definitions(d3vo_tools PRIVATE D3VO_VERSION="${PROJECT_VERSION}"
  D3VO_SOURCE_CONFIG_DIR="${D3VO_ROOT}/configs" D3VO_SOURCE_MODEL_DIR="${D3VO_ROOT}/models")
target_include_directories(d3vo_tools SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(d3vo_tools PUBLIC d3vo_common d3vo_eval d3vo_predictors d3vo_model_predictor d3vo_synth d3vo_infer d3vo_train d3vo_vo CLI11::CLI11 PRIVATE ${OpenCV_LIBS})

# `d3vo` without libtorch (it starts 4x faster); the commands that need libtorch run in d3vo-torch,
# built beside it, which `d3vo` hands their command lines to (torch_binary.h).
add_library(d3vo_tools_lite STATIC
  command.cc
  commands.cc
  eval_odom_command.cc
  info_command.cc
  report_command.cc
  synth_command.cc
  torch_binary.cc
  vo_command.cc
)
target_include_directories(d3vo_tools_lite PUBLIC ${D3VO_ROOT})
target_compile_definitions(d3vo_tools_lite PRIVATE D3VO_LITE=1 D3VO_VERSION="${PROJECT_VERSION}"
  D3VO_SOURCE_CONFIG_DIR="${D3VO_ROOT}/configs" D3VO_SOURCE_MODEL_DIR="${D3VO_ROOT}/models")
target_include_directories(d3vo_tools_lite SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(d3vo_tools_lite PUBLIC d3vo_common d3vo_eval d3vo_predictors d3vo_synth d3vo_vo CLI11::CLI11 PRIVATE ${OpenCV_LIBS})

# Front-end speed (ms per tracked frame at 512x256 and 640x480, 2000 points) on rendered frames:
# build/tools/vo_bench (here, not in vo/, because it renders its frames with tools/synth).
if(benchmark_FOUND)
  add_executable(vo_bench vo_bench.cc)
  target_link_libraries(vo_bench PRIVATE d3vo_vo d3vo_synth benchmark::benchmark ${OpenCV_LIBS})
  target_include_directories(vo_bench SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()

add_executable(d3vo-torch main.cc)
target_link_libraries(d3vo-torch PRIVATE d3vo_tools d3vo_train)

add_executable(d3vo main.cc)
target_compile_definitions(d3vo PRIVATE D3VO_LITE=1)
target_link_libraries(d3vo PRIVATE d3vo_tools_lite)
add_dependencies(d3vo d3vo-torch)
