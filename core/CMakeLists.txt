# avm_core: the on-car pipeline. OpenCV and Eigen only; never GL, never sim.
add_library(avm_core
  camera/kannala_brandt.cc
  camera/rig.cc
  geometry/pose.cc
  birdseye/bev_geometry.cc
  birdseye/bilinear_taps.cc
  birdseye/ground_projector.cc
  birdseye/stitcher.cc
  birdseye/vignetting.cc
  io/image_input.cc
  pipeline/attitude_estimator.cc
  pipeline/camera_health.cc
  pipeline/extrinsic_refiner.cc
  pipeline/flat_memory.cc
  pipeline/pipeline.cc
  motion/ego_motion.cc
  motion/klt.cc
  underbody/underbody.cc
  pad/pad_aligner.cc
  obstacles/near_obstacles.cc
)
target_include_directories(avm_core PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(avm_core PUBLIC ${OpenCV_LIBS} Eigen3::Eigen)
