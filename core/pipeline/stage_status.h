#pragma once
// The status every pipeline stage reports with its answer.

namespace avm {

enum class StageStatus { kOk, kDegraded, kUnavailable };
const char* StatusName(StageStatus status);  // "ok", "degraded", "unavailable"

}  // namespace avm
