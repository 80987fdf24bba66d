// The PNG figures of qdslam-eval: the cloud error histogram with its cumulative curve (the
// paper's distance-distribution figure) and the trajectory top view with ATE over time.
#pragma once

#include <string>
#include <vector>

#include "core/eval/cloud_eval.hpp"
#include "core/eval/trajectory_eval.hpp"

namespace qdslam {

// Throws IoError naming the file when it cannot be written.
void write_cloud_error_plot(const std::string& path, const CloudEvalResult& r);
void write_trajectory_plot(const std::string& path, const TrajectoryEvalResult& r);

}  // namespace qdslam
