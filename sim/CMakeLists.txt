# avm_sim: GL context, scenarios, scene, renderer, truth. Uses avm_core.
find_package(TinyGLTF REQUIRED)
add_library(avm_sim
  gl/osmesa_context.cc
  gl/gl_util.cc
  gl/gl_loader.cc
  scenario/json_reader.cc
  scenario/scenario.cc
  scenario/generator.cc
  scenario/trajectory.cc
  scenario/calibration_scene.cc
  scene/mesh.cc
  scene/textures.cc
  scene/primitives.cc
  scene/assets.cc
  scene/gltf_io.cc
  scene/world.cc
  render/renderer.cc
  render/camera_effects.cc
  render/faults.cc
  truth/frame_truth.cc
  cli/render_command.cc
  cli/assets_command.cc
  cli/process_command.cc
  cli/result_json.cc
  cli/run_command.cc
  cli/generate_command.cc
  cli/experiment_command.cc
  experiments/motion_experiments.cc
  eval/bev_metrics.cc
  eval/scenario_metrics.cc
  eval/report.cc
  eval/overlay.cc
)
target_include_directories(avm_sim PUBLIC ${CMAKE_SOURCE_DIR} ${OSMESA_INCLUDE_DIR})
target_link_libraries(avm_sim PUBLIC avm_core nlohmann_json::nlohmann_json glm::glm TinyGLTF::TinyGLTF
  ${OSMESA_LIBRARY} CLI11::CLI11)
target_compile_definitions(avm_sim PUBLIC GLM_FORCE_CXX17)

add_executable(avmbench cli/main.cc)
target_link_libraries(avmbench PRIVATE avm_sim)
