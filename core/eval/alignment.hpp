// Point-set alignment for the evaluators: the closed-form solvers live in core/geometry; this adds
// their JSON form for reports.
#pragma once

#include <nlohmann/json.hpp>

#include "core/geometry/alignment.hpp"

namespace qdslam {

// Serialises as {"scale", "rotation" (3x3 rows), "translation", "matrix" (4x4 rows)}.
void to_json(nlohmann::json& j, const Sim3& T);

}  // namespace qdslam
