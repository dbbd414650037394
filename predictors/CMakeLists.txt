# Every depth source of the VO (vo/predictor.h), one file each, and the registry that picks one by
# the `depth` option's enum. No libtorch here ...
add_library(d3vo_predictors STATIC
  ground_truth_predictor.cc
  oracle_predictor.cc
  registry.cc
  stereo_predictor.cc
)
target_include_directories(d3vo_predictors PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_predictors PUBLIC d3vo_common d3vo_vo)

# ... but for the trained model's predictor, which runs the networks through infer/.
add_library(d3vo_model_predictor STATIC model_predictor.cc)
target_include_directories(d3vo_model_predictor PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_model_predictor PUBLIC d3vo_predictors d3vo_infer)
