# Model loading, the torch predictor for the VO, depth evaluation. No sources yet: the target
# exists so that later parts and the binary link against a stable name.
add_library(d3vo_infer INTERFACE)
target_link_libraries(d3vo_infer INTERFACE d3vo_train)
