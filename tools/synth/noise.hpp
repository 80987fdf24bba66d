// Seeded procedural noise for the synthetic scene: integer hashing (for deterministic
// per-seed / per-frame streams) and 3-D gradient noise with fractal sums. Header-only
// because the texture builder calls these millions of times.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

namespace qdslam::synth {

// SplitMix64 finaliser: a cheap, well-mixed 64-bit hash.
inline std::uint64_t mix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

inline std::uint64_t hash_combine(std::uint64_t a, std::uint64_t b) { return mix64(a ^ mix64(b)); }

// Small deterministic generator (SplitMix64 stream) so that results do not depend on the
// standard library's distribution implementations.
class SplitMix {
 public:
  explicit SplitMix(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next() {
    state_ += 0x9e3779b97f4a7c15ULL;
    std::uint64_t z = state_;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1).
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

 private:
  std::uint64_t state_;
};

// Perlin's improved gradient noise in 3-D: C2 (quintic fade), zero at lattice points,
// values roughly in [-1, 1], lattice period 256.
class GradientNoise3 {
 public:
  explicit GradientNoise3(std::uint64_t seed) {
    std::array<std::uint8_t, 256> p{};
    for (int i = 0; i < 256; ++i) p[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(i);
    SplitMix rng(mix64(seed) ^ 0x5eedf00dULL);
    for (int i = 255; i > 0; --i) {
      const auto j = static_cast<std::size_t>(rng.next() % static_cast<std::uint64_t>(i + 1));
      std::swap(p[static_cast<std::size_t>(i)], p[j]);
    }
    for (std::size_t i = 0; i < 512; ++i) perm_[i] = p[i & 255];
    // A seed-dependent lattice offset so that different layers built from the same
    // permutation family do not share zero crossings at integer coordinates.
    offset_[0] = static_cast<float>(rng.uniform(0.0, 97.0));
    offset_[1] = static_cast<float>(rng.uniform(0.0, 97.0));
    offset_[2] = static_cast<float>(rng.uniform(0.0, 97.0));
  }

  float operator()(float x, float y, float z) const {
    x += offset_[0];
    y += offset_[1];
    z += offset_[2];
    const float fx = fast_floor(x), fy = fast_floor(y), fz = fast_floor(z);
    const int X = static_cast<int>(fx) & 255, Y = static_cast<int>(fy) & 255, Z = static_cast<int>(fz) & 255;
    x -= fx;
    y -= fy;
    z -= fz;
    const float u = fade(x), v = fade(y), w = fade(z);
    const int A = perm_[X] + Y, AA = perm_[A] + Z, AB = perm_[A + 1] + Z;
    const int B = perm_[X + 1] + Y, BA = perm_[B] + Z, BB = perm_[B + 1] + Z;
    const float x1 = x - 1.0f, y1 = y - 1.0f, z1 = z - 1.0f;
    return lerp(w,
                lerp(v, lerp(u, grad(perm_[AA], x, y, z), grad(perm_[BA], x1, y, z)),
                     lerp(u, grad(perm_[AB], x, y1, z), grad(perm_[BB], x1, y1, z))),
                lerp(v, lerp(u, grad(perm_[AA + 1], x, y, z1), grad(perm_[BA + 1], x1, y, z1)),
                     lerp(u, grad(perm_[AB + 1], x, y1, z1), grad(perm_[BB + 1], x1, y1, z1))));
  }

  // Fractal sum of `octaves` octaves, lacunarity 2, gain `gain`, normalised to about [-1, 1].
  float fbm(float x, float y, float z, int octaves, float gain = 0.5f) const {
    float sum = 0.0f, amp = 1.0f, norm = 0.0f;
    for (int o = 0; o < octaves; ++o) {
      sum += amp * (*this)(x, y, z);
      norm += amp;
      amp *= gain;
      x *= 2.03f;
      y *= 2.03f;
      z *= 2.03f;
    }
    return sum / norm;
  }

 private:
  // std::floor is a library call without SSE4.1; inputs here are far inside int range.
  static float fast_floor(float v) {
    const int i = static_cast<int>(v);
    return static_cast<float>(v < static_cast<float>(i) ? i - 1 : i);
  }
  static float fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }
  static float lerp(float t, float a, float b) { return a + t * (b - a); }
  static float grad(int hash, float x, float y, float z) {
    // The 12 cube-edge directions (4 repeated) of improved Perlin noise.
    const int h = hash & 15;
    const float u = h < 8 ? x : y;
    const float v = h < 4 ? y : (h == 12 || h == 14 ? x : z);
    return ((h & 1) ? -u : u) + ((h & 2) ? -v : v);
  }

  std::array<std::uint8_t, 512> perm_{};
  std::array<float, 3> offset_{};
};

}  // namespace qdslam::synth
