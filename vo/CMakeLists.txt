# The direct sparse odometry engine. Uses common and Ceres; never libtorch headers.
# No sources yet: the target exists so that later parts and the binary link against a stable name.
add_library(d3vo_vo INTERFACE)
target_link_libraries(d3vo_vo INTERFACE d3vo_common Ceres::ceres)
