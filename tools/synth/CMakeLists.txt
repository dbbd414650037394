# The synthetic stereo-video renderer (no libtorch, no OpenCV in its headers).
add_library(d3vo_synth STATIC
  layout_writer.cc
  renderer.cc
  scene.cc
  sequence.cc
  texture.cc
  worlds.cc
)
target_include_directories(d3vo_synth PUBLIC ${D3VO_ROOT})
target_link_libraries(d3vo_synth PUBLIC d3vo_common)
add_executable(synth_try /tmp/synthtry/try.cc)
target_link_libraries(synth_try PRIVATE d3vo_synth)
