#pragma once
// results.jsonl: one JSON object a frame with what the pipeline said, as
// `avmbench run` and `avmbench process` write it.

#include <nlohmann/json.hpp>

#include "core/pipeline/pipeline.h"

namespace avm::sim {

// The near-obstacle corners of a frame, by corner name, and the stage's time.
nlohmann::json CornersJson(const NearObstacleResult& o);
// A body attitude (or a change of it) as {roll_deg, pitch_deg, height_mm}.
nlohmann::json AttitudeJson(const BodyAttitude& a);
// The whole line for frame `frame` captured at `t_s`.
nlohmann::json ResultJson(int frame, double t_s, const FrameResult& r);

}  // namespace avm::sim
