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

# Rendering speed (frames/s at 512x256 stereo, one thread): build/tools/synth/synth_bench
if(benchmark_FOUND)
  add_executable(synth_bench synth_bench.cc)
  target_link_libraries(synth_bench PRIVATE d3vo_synth benchmark::benchmark)
endif()
