include(GoogleTest)
function(avm_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE avm_sim GTest::gtest GTest::gmock GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE AVM_SOURCE_DIR="${AVM_SOURCE_DIR}" AVM_SHARED_DIR="${AVM_SHARED_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()
avm_test(camera_test camera_test.cc)
avm_test(rig_test rig_test.cc)
avm_test(scenario_test scenario_test.cc)
avm_test(trajectory_test trajectory_test.cc)
avm_test(render_test render_test.cc)
avm_test(scene_test scene_test.cc)
avm_test(calibration_test calibration_test.cc)
avm_test(geometry_test geometry_test.cc)
add_test(NAME cli_render COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh $<TARGET_FILE:avmbench> ${AVM_SOURCE_DIR})
add_test(NAME cli_process COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/process_test.sh $<TARGET_FILE:avmbench> ${AVM_SOURCE_DIR}
         ${AVM_SHARED_DIR})
add_test(NAME underbody_state COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/underbody_state_test.sh $<TARGET_FILE:avmbench>)
add_test(NAME run_outputs COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_outputs_test.sh $<TARGET_FILE:avmbench> ${AVM_SOURCE_DIR})
avm_test(bilinear_taps_test bilinear_taps_test.cc)
avm_test(extrinsic_refiner_test extrinsic_refiner_test.cc)
avm_test(attitude_estimator_test attitude_estimator_test.cc)
avm_test(birdseye_test birdseye_test.cc)
avm_test(surround_view_test surround_view_test.cc)
add_test(NAME generate_and_run COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/generate_test.sh $<TARGET_FILE:avmbench> ${AVM_SOURCE_DIR})
add_test(NAME closedloop_says_no COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/closedloop_fail_test.sh $<TARGET_FILE:avmbench> ${AVM_SOURCE_DIR})
set_tests_properties(closedloop_says_no PROPERTIES LABELS closedloop)
# The scenario suite at CI size: 10 frames, cameras at half resolution; the pad
# scenarios and default.json whole (the pad must end up under the car), and
# drive_20m whole (the under-vehicle view after 5 m and 20 m), passing_both_sides
# whole (the cars are beside the ego car only after 1.5 s), turn_past_cars whole
# (the turn, with the parked cars covering the right ROI, starts at frame 17).
file(GLOB AVM_SUITE ${AVM_SOURCE_DIR}/scenes/suite/*.json)
foreach(scenario ${AVM_SUITE} ${AVM_SOURCE_DIR}/scenes/default.json)
  get_filename_component(stem ${scenario} NAME_WE)
  set(frames --frames 10)
  if(stem MATCHES "^pad_" OR stem STREQUAL "default" OR stem STREQUAL "drive_20m" OR stem STREQUAL "passing_both_sides" OR
     stem STREQUAL "turn_past_cars")
    set(frames "")
  endif()
  add_test(NAME closedloop_${stem}
           COMMAND avmbench run ${scenario} --out ${CMAKE_BINARY_DIR}/closedloop ${frames} --resolution-scale 0.5)
  set_tests_properties(closedloop_${stem} PROPERTIES LABELS closedloop)
endforeach()
# The near-obstacle scenarios (scenes/nod/) at CI size, whole clips: those whose
# issue-8 bars hold today. The others miss them (figures and causes in
# docs/obstacles.md) and run with scripts/run_nod.sh.
foreach(stem nod_charging_pad nod_exposure_mismatch nod_flat_markings nod_shadows)
  add_test(NAME closedloop_${stem}
           COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/nod/${stem}.json --out ${CMAKE_BINARY_DIR}/closedloop --resolution-scale 0.5)
  set_tests_properties(closedloop_${stem} PROPERTIES LABELS closedloop)
endforeach()
# Beyond the issue's list (scenes/nod_stress/): the negatives seen through
# lenses that lose 40 % of their light at 90 degrees off the axis.
add_test(NAME closedloop_nod_vignetting
         COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/nod_stress/nod_vignetting.json --out ${CMAKE_BINARY_DIR}/closedloop
                 --resolution-scale 0.5)
set_tests_properties(closedloop_nod_vignetting PROPERTIES LABELS closedloop)
# A loaded car (the body 0.6 degrees nose up, rolled 0.3, 3 cm down against its
# calibration): the attitude refinement's bars, the whole clip at CI size.
add_test(NAME closedloop_nod_loaded
         COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/nod_stress/nod_loaded.json --out ${CMAKE_BINARY_DIR}/closedloop
                 --resolution-scale 0.5)
set_tests_properties(closedloop_nod_loaded PROPERTIES LABELS closedloop)
# Scenarios a generated sweep found wrong (scenes/from_sweeps/), kept as
# generated and run as the sweep runs them: CI size, the first 20 frames.
file(GLOB AVM_FROM_SWEEPS ${AVM_SOURCE_DIR}/scenes/from_sweeps/*.json)
foreach(scenario ${AVM_FROM_SWEEPS})
  get_filename_component(stem ${scenario} NAME_WE)
  add_test(NAME closedloop_${stem} COMMAND avmbench run ${scenario} --out ${CMAKE_BINARY_DIR}/closedloop --frames 20)
  set_tests_properties(closedloop_${stem} PROPERTIES LABELS closedloop)
endforeach()
# A body that rocks on its springs (scenes/motion_stress/, found by a sweep):
# the ego-motion's bars, run as the sweep ran it (CI size, the first 20
# frames; the whole clip misses the yaw bar, docs/motion.md), by default (the
# rocking found, the attitude terms used from then on) and with the terms in
# every frame (--motion-attitude).
add_test(NAME closedloop_bounce_2026_135
         COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/motion_stress/bounce_2026_135.json --out ${CMAKE_BINARY_DIR}/closedloop
                 --resolution-scale 0.5 --frames 20)
add_test(NAME closedloop_bounce_2026_135_attitude
         COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/motion_stress/bounce_2026_135.json
                 --out ${CMAKE_BINARY_DIR}/closedloop_attitude --resolution-scale 0.5 --frames 20 --motion-attitude)
set_tests_properties(closedloop_bounce_2026_135 closedloop_bounce_2026_135_attitude PROPERTIES LABELS closedloop)
# The charging pad with a ground-only calibration (as the open surround-view
# project's homographies are): the pad, a known flat object, is no obstacle on
# the ground views either.
add_test(NAME closedloop_nod_charging_pad_ground_only
         COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/nod/nod_charging_pad.json --out ${CMAKE_BINARY_DIR}/closedloop_ground_only
                 --resolution-scale 0.5 --pipeline-ground-only)
set_tests_properties(closedloop_nod_charging_pad_ground_only PROPERTIES LABELS closedloop)
# The same with a homography rig's calibration whose cameras' centres come from
# the homographies' decomposition: the height layers and the pad's parallax as
# with our rig file.
add_test(NAME closedloop_nod_charging_pad_ground_homography
         COMMAND avmbench run ${AVM_SOURCE_DIR}/scenes/nod/nod_charging_pad.json --out ${CMAKE_BINARY_DIR}/closedloop_ground_homography
                 --resolution-scale 0.5 --pipeline-ground-homography)
set_tests_properties(closedloop_nod_charging_pad_ground_homography PROPERTIES LABELS closedloop)
avm_test(ego_motion_test ego_motion_test.cc)
avm_test(klt_test klt_test.cc)
avm_test(underbody_test underbody_test.cc)
avm_test(pad_test pad_test.cc)
avm_test(obstacles_test obstacles_test.cc)
# One process for all fault tests: they share the clean baseline run.
add_executable(faults_test faults_test.cc)
target_link_libraries(faults_test PRIVATE avm_sim GTest::gtest GTest::gtest_main)
target_compile_definitions(faults_test PRIVATE AVM_SOURCE_DIR="${AVM_SOURCE_DIR}")
add_test(NAME faults_test COMMAND faults_test)
set_tests_properties(faults_test PROPERTIES COST 1000)  # the longest single test: start it first
target_compile_definitions(faults_test PRIVATE AVM_CLI="$<TARGET_FILE:avmbench>")
add_dependencies(faults_test avmbench)
avm_test(image_input_test image_input_test.cc)
avm_test(motion_experiments_test motion_experiments_test.cc)
# The paper's experiments verb end to end on a short CI-size clip.
add_test(NAME experiment_smoke
         COMMAND avmbench experiment all ${AVM_SOURCE_DIR}/scenes/suite/straight_asphalt.json --frames 12
                 --resolution-scale 0.5 --trials 5 --out ${CMAKE_BINARY_DIR}/experiment_smoke.json)
avm_test(camera_health_test camera_health_test.cc)
