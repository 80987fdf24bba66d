// Best-first match propagation (see propagation.hpp).
#include "core/dense/propagation.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <utility>

namespace qdslam {
namespace {

// Scores are bucketed this finely for the best-first order: O(1) pushes and pops instead of a
// binary heap, and ties beyond 1/1024 of the score range do not matter.
constexpr int kScoreBuckets = 1024;

// What a popped match needs, held in the queue entry itself (no random access to the matches).
struct Entry {
  float depth;
  std::int16_t x, y, dx, dy;  // first pixel, integer disparity second - first
};

class BucketQueue {
 public:
  BucketQueue() : buckets_(kScoreBuckets) {}
  void push(float score, const Entry& e) {
    const int b = std::clamp(static_cast<int>(std::floor((score + 1.0f) * 0.5f * kScoreBuckets)), 0, kScoreBuckets - 1);
    buckets_[static_cast<std::size_t>(b)].push_back(e);
    top_ = std::max(top_, b);
    ++size_;
  }
  bool empty() const { return size_ == 0; }
  Entry pop() {
    while (buckets_[static_cast<std::size_t>(top_)].empty()) --top_;
    auto& b = buckets_[static_cast<std::size_t>(top_)];
    const Entry e = b.back();
    b.pop_back();
    --size_;
    return e;
  }

 private:
  std::vector<std::vector<Entry>> buckets_;
  int top_ = 0;
  std::size_t size_ = 0;
};

// The 3 x 3 score blocks of recently tried first pixels. A pixel that fails is tried again from
// its other matched neighbours, most often with the same predicted position (a third of
// propagation's scores were such repeats): those read the block instead of scoring it again.
// Direct-mapped by first pixel, so exact: a slot holds one pixel's block at one centre, or nothing.
class BlockCache {
 public:
  explicit BlockCache(std::size_t pixels) : slots_(std::bit_ceil(std::clamp<std::size_t>(pixels, 1, kMaxSlots))) {}
  // Fills `block` from the slot when it holds this pixel's block at this centre.
  void load(std::size_t first, ScoreBlock& block) const {
    const Slot& s = slots_[first & (slots_.size() - 1)];
    if (s.first == static_cast<std::int64_t>(first) && s.cx == block.centre.x && s.cy == block.centre.y)
      std::memcpy(block.values, s.values, sizeof s.values);
  }
  void store(std::size_t first, const ScoreBlock& block) {
    Slot& s = slots_[first & (slots_.size() - 1)];
    s.first = static_cast<std::int64_t>(first);
    s.cx = block.centre.x;
    s.cy = block.centre.y;
    std::memcpy(s.values, block.values, sizeof s.values);
  }

 private:
  // 48 bytes a slot: 3 MB at most, however large the image (retries come soon after the first try).
  static constexpr std::size_t kMaxSlots = std::size_t{1} << 16;
  struct Slot {
    std::int64_t first = -1;
    int cx = 0, cy = 0;
    float values[9] = {};
  };
  std::vector<Slot> slots_;
};

}  // namespace

PropagationResult propagate(const PairContext& ctx, std::vector<PixelMatch> seeds) {
  PropagationResult res;
  const int w1 = ctx.geometry.first().width(), h1 = ctx.geometry.first().height();
  const int w2 = ctx.geometry.second().width(), h2 = ctx.geometry.second().height();
  // closed1: matched, tried too often or unusable (border, mask, no ray): never tried again.
  std::vector<std::uint8_t> closed1(static_cast<std::size_t>(w1) * h1, 0), taken2(static_cast<std::size_t>(w2) * h2, 0);
  std::vector<std::uint8_t> tries(static_cast<std::size_t>(w1) * h1, 0);
  for (int y = 0; y < h1; ++y)
    for (int x = 0; x < w1; ++x)
      if (!ctx.usable_first(x, y)) closed1[static_cast<std::size_t>(y) * static_cast<std::size_t>(w1) + static_cast<std::size_t>(x)] = 1;
  auto idx1 = [&](cv::Point p) { return static_cast<std::size_t>(p.y) * static_cast<std::size_t>(w1) + p.x; };
  auto idx2 = [&](cv::Point p) { return static_cast<std::size_t>(p.y) * static_cast<std::size_t>(w2) + p.x; };

  std::stable_sort(seeds.begin(), seeds.end(), [](const PixelMatch& a, const PixelMatch& b) { return a.score > b.score; });
  auto entry = [](const PixelMatch& m) {
    return Entry{m.depth, static_cast<std::int16_t>(m.first.x), static_cast<std::int16_t>(m.first.y),
                 static_cast<std::int16_t>(m.second.x - m.first.x), static_cast<std::int16_t>(m.second.y - m.first.y)};
  };
  BucketQueue queue;
  res.matches.reserve(static_cast<std::size_t>(w1) * static_cast<std::size_t>(h1) / 2);
  std::vector<std::uint8_t> seeded(closed1.size(), 0);
  for (const PixelMatch& s : seeds) {
    if (seeded[idx1(s.first)] || taken2[idx2(s.second)]) continue;
    seeded[idx1(s.first)] = 1;
    closed1[idx1(s.first)] = 1;
    taken2[idx2(s.second)] = 1;
    queue.push(s.score, entry(s));
    res.matches.push_back(s);
  }
  res.seeds = res.matches.size();

  const int radius = std::max(1, ctx.config.propagation_window / 2);
  const double beta2 = ctx.config.beta * ctx.config.beta;
  const float tau = static_cast<float>(ctx.config.tau);
  const std::size_t span = static_cast<std::size_t>(2 * radius + 1);
  BlockCache cache(closed1.size());
  while (!queue.empty()) {
    const Entry m = queue.pop();
    const cv::Point disparity(m.dx, m.dy);
    for (int oy = -radius; oy <= radius; ++oy) {
      const int y = m.y + oy;
      if (y < 0 || y >= h1) continue;
      // Once a region is matched nearly every neighbour is closed: skip whole closed rows.
      if (m.x - radius >= 0 && m.x + radius < w1) {
        const std::uint8_t* row = &closed1[static_cast<std::size_t>(y) * static_cast<std::size_t>(w1) + static_cast<std::size_t>(m.x - radius)];
        if (std::memchr(row, 0, span) == nullptr) continue;
      }
      for (int ox = -radius; ox <= radius; ++ox) {
        if (ox == 0 && oy == 0) continue;
        const cv::Point u(m.x + ox, y);
        if (u.x < 0 || u.x >= w1) continue;
        const std::size_t iu = idx1(u);
        if (closed1[iu]) continue;
        const cv::Point centre = u + disparity;
        const auto line = ctx.geometry.local_line(u.x, u.y, m.depth);
        ++res.counts.tried;
        if (!line) {
          ++res.counts.depth;
          if (++tries[iu] >= kMaxPropagationTries) closed1[iu] = 1;
          continue;
        }
        if (!ctx.textured(u.x, u.y, line->direction)) {
          ++res.counts.textureless;
          closed1[iu] = 1;  // the window will not gain texture for another seed
          continue;
        }
        // Candidates: the free pixels of the 3x3 block around the prediction that are within beta
        // of the seed's disparity and on the epipolar line.
        const Eigen::Vector2d normal(-line->direction.y(), line->direction.x());
        ScoreBlock scores(ctx.matcher, u, centre);
        cache.load(iu, scores);
        float best = -1.0f;
        cv::Point best_v;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const cv::Point v(centre.x + dx, centre.y + dy);
            if (dx * dx + dy * dy > beta2 || !ctx.usable_second(v.x, v.y) || taken2[idx2(v)]) continue;
            if (std::abs(normal.dot(Eigen::Vector2d(v.x, v.y) - line->point)) > kLineTolerancePx) continue;
            const float s = scores.at(v);
            if (s > best) {
              best = s;
              best_v = v;
            }
          }
        }
        // A try that fails leaves the pixel open (until its last try): its block is kept.
        const auto failed = [&] {
          if (++tries[iu] >= kMaxPropagationTries) {
            closed1[iu] = 1;
          } else {
            cache.store(iu, scores);
          }
        };
        if (best <= -1.0f) {
          ++res.counts.no_candidate;
          failed();
          continue;
        }
        if (best <= tau) {
          ++res.counts.low_score;
          failed();
          continue;
        }
        const auto accepted = finish_match(ctx, u, best_v, best, *line, scores, 0, res.counts);
        if (!accepted) {
          failed();
          continue;
        }
        closed1[iu] = 1;
        taken2[idx2(best_v)] = 1;
        queue.push(accepted->score, entry(*accepted));
        res.matches.push_back(*accepted);
        ++res.propagated;
      }
    }
  }
  return res;
}

}  // namespace qdslam
