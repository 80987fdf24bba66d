// JSON form of a similarity (see alignment.hpp).
#include "core/eval/alignment.hpp"

namespace qdslam {

void to_json(nlohmann::json& j, const Sim3& T) {
  auto rows = [](const auto& m) {
    nlohmann::json out = nlohmann::json::array();
    for (Eigen::Index r = 0; r < m.rows(); ++r) {
      nlohmann::json row = nlohmann::json::array();
      for (Eigen::Index col = 0; col < m.cols(); ++col) row.push_back(m(r, col));
      out.push_back(row);
    }
    return out;
  };
  j = nlohmann::json{{"scale", T.s},
                     {"rotation", rows(T.R)},
                     {"translation", {T.t.x(), T.t.y(), T.t.z()}},
                     {"matrix", rows(T.matrix())}};
}

}  // namespace qdslam
