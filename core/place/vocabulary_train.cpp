// Vocabulary training: hierarchical k-medians in Hamming space. Each node's descriptors are
// split into k clusters (k-means++ seeding, then alternating nearest-centre assignment and
// majority-bit centres, which minimise the summed Hamming distance of a cluster), level by level
// down to depth L; the leaves become the words and get IDF weights from the training images.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <random>
#include <string>

#include "core/base/error.hpp"
#include "core/features/matching.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam {

void VocabularyParams::check() const {
  auto fail = [](const std::string& key, long long value, const std::string& allowed) {
    throw ConfigError("vocabulary key '" + key + "' (" + std::to_string(value) + ") must be " + allowed);
  };
  if (branching < 2 || branching > 64) fail("branching", branching, "in [2, 64]");
  if (levels < 1 || levels > 12) fail("levels", levels, "in [1, 12]");
  if (max_iterations < 1 || max_iterations > 1000) fail("max_iterations", max_iterations, "in [1, 1000]");
  if (std::pow(static_cast<double>(branching), levels) > static_cast<double>(1 << 24))
    throw ConfigError("vocabulary keys 'branching' (" + std::to_string(branching) + ") and 'levels' (" +
                      std::to_string(levels) + "): branching^levels must not exceed 2^24 words");
}

namespace {

using Clock = std::chrono::steady_clock;

// Portable draws from mt19937_64 (the standard distributions differ between libraries).
struct Rng {
  std::mt19937_64 engine;
  double uniform() { return static_cast<double>(engine() >> 11) * 0x1.0p-53; }
  std::size_t below(std::size_t n) { return static_cast<std::size_t>(engine() % n); }
};

struct Cluster {
  std::array<std::uint8_t, kDescriptorBytes> centre{};
  std::vector<std::uint32_t> members;
};

class KMedians {
 public:
  KMedians(const std::vector<std::uint8_t>& data, int k, int max_iterations, Rng& rng)
      : data_(data), k_(k), max_iterations_(max_iterations), rng_(rng) {}

  std::vector<Cluster> split(const std::vector<std::uint32_t>& members) {
    if (members.size() <= static_cast<std::size_t>(k_)) return distinct(members);
    seed(members);
    std::vector<int> labels(members.size()), next(members.size());
    assign(members, labels);
    for (int it = 0; it < max_iterations_; ++it) {
      update_centres(members, labels);
      assign(members, next);
      if (next == labels) break;
      labels.swap(next);
    }
    std::vector<Cluster> out(centres_.size());
    for (std::size_t c = 0; c < centres_.size(); ++c) out[c].centre = centres_[c];
    for (std::size_t i = 0; i < members.size(); ++i)
      out[static_cast<std::size_t>(labels[i])].members.push_back(members[i]);
    std::erase_if(out, [](const Cluster& c) { return c.members.empty(); });
    return out;
  }

 private:
  const std::uint8_t* at(std::uint32_t i) const {
    return data_.data() + static_cast<std::size_t>(i) * kDescriptorBytes;
  }

  // Few descriptors: each distinct one is its own cluster.
  std::vector<Cluster> distinct(const std::vector<std::uint32_t>& members) const {
    std::vector<Cluster> out;
    for (const std::uint32_t m : members) {
      auto same = std::find_if(out.begin(), out.end(), [&](const Cluster& c) {
        return std::memcmp(c.centre.data(), at(m), kDescriptorBytes) == 0;
      });
      if (same == out.end()) {
        out.emplace_back();
        std::memcpy(out.back().centre.data(), at(m), kDescriptorBytes);
        same = out.end() - 1;
      }
      same->members.push_back(m);
    }
    return out;
  }

  // k-means++: each further centre is drawn with probability proportional to its squared
  // distance to the nearest centre so far (stops early when every descriptor is a centre's copy).
  void seed(const std::vector<std::uint32_t>& members) {
    centres_.clear();
    auto add = [&](std::uint32_t m) {
      centres_.emplace_back();
      std::memcpy(centres_.back().data(), at(m), kDescriptorBytes);
    };
    add(members[rng_.below(members.size())]);
    nearest_.assign(members.size(), 0.0);
    for (std::size_t i = 0; i < members.size(); ++i) {
      const double d = orb_distance(at(members[i]), centres_[0].data());
      nearest_[i] = d * d;
    }
    while (centres_.size() < static_cast<std::size_t>(k_)) {
      double total = 0.0;
      for (const double d : nearest_) total += d;
      if (total <= 0.0) break;
      const double r = rng_.uniform() * total;
      double acc = 0.0;
      std::size_t pick = members.size() - 1;
      for (std::size_t i = 0; i < members.size(); ++i) {
        acc += nearest_[i];
        if (acc > r && nearest_[i] > 0.0) {
          pick = i;
          break;
        }
      }
      add(members[pick]);
      const std::uint8_t* c = centres_.back().data();
      for (std::size_t i = 0; i < members.size(); ++i) {
        const double d = orb_distance(at(members[i]), c);
        nearest_[i] = std::min(nearest_[i], d * d);
      }
    }
  }

  void assign(const std::vector<std::uint32_t>& members, std::vector<int>& labels) const {
    for (std::size_t i = 0; i < members.size(); ++i) {
      const std::uint8_t* d = at(members[i]);
      int best = 0, best_d = 257;
      for (std::size_t c = 0; c < centres_.size(); ++c) {
        const int h = orb_distance(d, centres_[c].data());
        if (h < best_d) {
          best_d = h;
          best = static_cast<int>(c);
        }
      }
      labels[i] = best;
    }
  }

  // Majority bit per position (a tie gives 0). An empty cluster is moved onto the descriptor
  // farthest from its own centre, so that a node keeps k children while it has k distinct descriptors.
  void update_centres(const std::vector<std::uint32_t>& members, const std::vector<int>& labels) {
    const std::size_t kc = centres_.size();
    counts_.assign(kc * 256, 0);
    sizes_.assign(kc, 0);
    for (std::size_t i = 0; i < members.size(); ++i) {
      const std::uint8_t* d = at(members[i]);
      std::uint32_t* c = counts_.data() + static_cast<std::size_t>(labels[i]) * 256;
      ++sizes_[static_cast<std::size_t>(labels[i])];
      for (int j = 0; j < kDescriptorBytes; ++j) {
        const unsigned b = d[j];
        for (int bit = 0; bit < 8; ++bit) c[j * 8 + bit] += (b >> bit) & 1u;
      }
    }
    for (std::size_t c = 0; c < kc; ++c) {
      if (sizes_[c] == 0) {
        reseed_empty(members, labels, c);
        continue;
      }
      const std::uint32_t* cnt = counts_.data() + c * 256;
      for (int j = 0; j < kDescriptorBytes; ++j) {
        unsigned byte = 0;
        for (int bit = 0; bit < 8; ++bit)
          if (2 * cnt[j * 8 + bit] > sizes_[c]) byte |= 1u << bit;
        centres_[c][static_cast<std::size_t>(j)] = static_cast<std::uint8_t>(byte);
      }
    }
  }

  void reseed_empty(const std::vector<std::uint32_t>& members, const std::vector<int>& labels, std::size_t empty) {
    int worst_d = 0;
    std::size_t worst = 0;
    for (std::size_t i = 0; i < members.size(); ++i) {
      const std::size_t own = static_cast<std::size_t>(labels[i]);
      if (own == empty || sizes_[own] < 2) continue;
      const int d = orb_distance(at(members[i]), centres_[own].data());
      if (d > worst_d) {
        worst_d = d;
        worst = i;
      }
    }
    if (worst_d == 0) return;
    std::memcpy(centres_[empty].data(), at(members[worst]), kDescriptorBytes);
    --sizes_[static_cast<std::size_t>(labels[worst])];
    sizes_[empty] = 1;
  }

  const std::vector<std::uint8_t>& data_;
  int k_, max_iterations_;
  Rng& rng_;
  std::vector<std::array<std::uint8_t, kDescriptorBytes>> centres_;
  std::vector<double> nearest_;
  std::vector<std::uint32_t> counts_, sizes_;
};

}  // namespace

Vocabulary Vocabulary::train(const std::vector<cv::Mat>& descriptors_per_image, const VocabularyParams& params,
                             const VocabularyProgress& progress) {
  params.check();
  const auto start = Clock::now();
  std::size_t total = 0;
  for (std::size_t i = 0; i < descriptors_per_image.size(); ++i) {
    const cv::Mat& d = descriptors_per_image[i];
    if (d.empty()) continue;
    if (d.type() != CV_8UC1 || d.cols != kDescriptorBytes)
      throw InputError("Vocabulary::train: descriptors of image " + std::to_string(i) + " must be N x 32 CV_8U, got " +
                       std::to_string(d.rows) + " x " + std::to_string(d.cols) + " of type " +
                       std::to_string(d.type()));
    total += static_cast<std::size_t>(d.rows);
  }
  if (total == 0) throw InputError("Vocabulary::train: no descriptors to train on");
  if (total > 0xffffffffu) throw InputError("Vocabulary::train: more than 2^32 descriptors");

  std::vector<std::uint8_t> data;
  data.reserve(total * kDescriptorBytes);
  for (const cv::Mat& d : descriptors_per_image)
    for (int r = 0; r < d.rows; ++r)
      data.insert(data.end(), d.ptr<std::uint8_t>(r), d.ptr<std::uint8_t>(r) + kDescriptorBytes);

  Vocabulary v;
  v.branching_ = params.branching;
  v.levels_ = params.levels;
  v.nodes_.push_back({});
  v.centres_.assign(kDescriptorBytes, 0);

  Rng rng{std::mt19937_64(params.seed)};
  KMedians kmedians(data, params.branching, params.max_iterations, rng);
  struct Pending {
    NodeId node;
    std::vector<std::uint32_t> members;
  };
  std::vector<Pending> current(1);
  current[0].node = 0;
  current[0].members.resize(total);
  for (std::uint32_t i = 0; i < total; ++i) current[0].members[i] = i;

  for (int depth = 0; depth < params.levels && !current.empty(); ++depth) {
    std::vector<Pending> next;
    std::size_t created = 0;
    for (Pending& p : current) {
      std::vector<Cluster> clusters = kmedians.split(p.members);
      p.members = {};
      if (clusters.size() < 2) continue;  // one distinct descriptor: the node stays a leaf
      const auto first = static_cast<NodeId>(v.nodes_.size());
      v.nodes_[p.node].first_child = first;
      v.nodes_[p.node].num_children = static_cast<std::uint32_t>(clusters.size());
      for (Cluster& c : clusters) {
        const auto id = static_cast<NodeId>(v.nodes_.size());
        v.nodes_.push_back({});
        v.centres_.insert(v.centres_.end(), c.centre.begin(), c.centre.end());
        if (depth + 1 < params.levels && c.members.size() > 1) next.push_back({id, std::move(c.members)});
      }
      created += clusters.size();
    }
    current = std::move(next);
    if (progress) progress(depth + 1, created, std::chrono::duration<double>(Clock::now() - start).count());
  }

  WordId words = 0;
  for (Node& n : v.nodes_)
    if (n.num_children == 0) n.word = words++;

  // IDF over the images that have descriptors: ln(N / n_w), n_w = images with word w at least once.
  std::vector<std::uint32_t> images_with(words, 0), last_image(words, 0xffffffffu);
  std::uint32_t images = 0;
  for (const cv::Mat& d : descriptors_per_image) {
    if (d.empty()) continue;
    for (int r = 0; r < d.rows; ++r) {
      const WordId w = v.word_of(d.ptr<std::uint8_t>(r));
      if (last_image[w] != images) {
        last_image[w] = images;
        ++images_with[w];
      }
    }
    ++images;
  }
  v.weights_.resize(words);
  for (WordId w = 0; w < words; ++w)
    v.weights_[w] =
        static_cast<float>(std::log(static_cast<double>(images) / std::max<std::uint32_t>(images_with[w], 1)));
  return v;
}

}  // namespace qdslam
