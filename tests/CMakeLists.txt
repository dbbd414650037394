include(GoogleTest)

add_library(d3vo_test_util STATIC test_util.cc)
target_include_directories(d3vo_test_util PUBLIC ${D3VO_ROOT})
target_compile_definitions(d3vo_test_util PRIVATE
  D3VO_SAMPLE_DATA_DIR="${D3VO_ROOT}/../shared/data" D3VO_CONFIG_DIR="${D3VO_ROOT}/configs")
target_link_libraries(d3vo_test_util PUBLIC GTest::gtest Eigen3::Eigen)

# The common layer: no libtorch, so it builds and starts fast.
add_executable(common_tests
  common/alignment_test.cc
  common/camera_test.cc
  common/config_test.cc
  common/datasets_test.cc
  common/image_test.cc
  common/depth_metrics_test.cc
  common/prediction_quality_test.cc
  common/kitti_depth_test.cc
  common/lie_test.cc
  common/logging_test.cc
  common/png_decode_test.cc
  common/stereo_matching_test.cc
  common/trajectory_test.cc
  common/zip_check_test.cc
  layering_test.cc
)
target_compile_definitions(common_tests PRIVATE D3VO_SOURCE_DIR="${D3VO_ROOT}")
target_link_libraries(common_tests PRIVATE d3vo_common d3vo_test_util GTest::gtest_main ${D3VO_YAML_TARGET}
  ${OpenCV_LIBS} ${DEFLATE_LIBRARY})
target_include_directories(common_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS} ${DEFLATE_INCLUDE_DIR})
gtest_discover_tests(common_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS common)

# The d3vo binary end to end: exit codes and messages on good and bad input.
add_executable(tools_tests tools/cli_test.cc tools/cli_util.cc tools/cli_robustness_test.cc
  tools/cli_learning_robustness_test.cc tools/report_test.cc)
target_compile_definitions(tools_tests PRIVATE D3VO_BINARY="$<TARGET_FILE:d3vo>" D3VO_SOURCE_DIR="${D3VO_ROOT}")
target_link_libraries(tools_tests PRIVATE d3vo_common d3vo_test_util GTest::gtest_main)
add_dependencies(tools_tests d3vo)
gtest_discover_tests(tools_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS tools)

# Odometry metrics and plots (no libtorch).
add_executable(eval_tests tools/odometry_metrics_test.cc)
target_link_libraries(eval_tests PRIVATE d3vo_eval d3vo_test_util GTest::gtest_main)
gtest_discover_tests(eval_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS eval)

# The synthetic renderer: exact ground truth, layouts, determinism (no libtorch).
add_executable(synth_tests tools/synth_test.cc)
target_link_libraries(synth_tests PRIVATE d3vo_synth d3vo_test_util GTest::gtest_main)
gtest_discover_tests(synth_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS synth)

# The VO engine (no libtorch; Ceres as the reference solver), with frames rendered by the synthetic renderer.
add_executable(vo_tests vo/vo_test.cc vo/schur_test.cc vo/window_test.cc vo/system_test.cc vo/immature_test.cc
  vo/step_check_test.cc vo/keyframe_policy_test.cc vo/virtual_stereo_test.cc
  vo/factors/depth_priors_test.cc vo/factors/frame_priors_test.cc vo/factors/marginalization_prior_test.cc
  vo/factors/photometric_factor_test.cc vo/factors/pose_factors_test.cc vo/factors/virtual_stereo_factor_test.cc
  predictors/oracle_test.cc predictors/registry_test.cc)
target_link_libraries(vo_tests PRIVATE d3vo_vo d3vo_predictors d3vo_synth d3vo_eval d3vo_test_util Ceres::ceres
  GTest::gtest_main)
gtest_discover_tests(vo_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS vo)

# The learning half and the model at run time in one binary (each libtorch test binary costs a start):
# the networks, the model file, inference; the loss, the training data, the trainer and export.
# Data-parallel training runs the d3vo binary (two ranks as two processes).
add_executable(train_tests train/fixtures.cc train/loss_test.cc train/train_data_test.cc train/trainer_test.cc
  train/distributed_test.cc tools/cli_util.cc
  infer/infer_test.cc infer/model_file_test.cc infer/networks_test.cc)
target_compile_definitions(train_tests PRIVATE D3VO_SOURCE_DIR="${D3VO_ROOT}" D3VO_BINARY="$<TARGET_FILE:d3vo>")
add_dependencies(train_tests d3vo)
target_link_libraries(train_tests PRIVATE d3vo_model_predictor d3vo_infer d3vo_train d3vo_vo d3vo_synth d3vo_test_util GTest::gtest_main)
gtest_discover_tests(train_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS train)
