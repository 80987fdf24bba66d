// Under ThreadSanitizer only (tests/CMakeLists.txt): a correct program that hands data to TBB
// worker threads the ways our stages do — a parallel_for reading the caller's objects, a flow graph
// passing shared_ptr messages between nodes. With Debian's uninstrumented libtbb TSan reports ~70
// races here (it cannot see the scheduler's hand-offs); with the TSan build of libtbb
// (scripts/build-tsan-tbb, on LD_LIBRARY_PATH in scripts/tsan and the tsan test preset) none. So a
// report here means the TSan runs are not using the instrumented library, and their reports from
// inside TBB would be noise. Exit code: 0 and the right sums, or TSan's own failure exit code.
#include <tbb/flow_graph.h>
#include <tbb/parallel_for.h>

#include <atomic>
#include <cstdio>
#include <memory>
#include <vector>

namespace {
struct Message {
  std::shared_ptr<std::vector<int>> data;
  int id = 0;
};
}  // namespace

int main() {
  std::vector<int> values(100000, 1);
  for (int round = 0; round < 20; ++round) {
    const std::vector<int> addend(1000, round);  // written by this thread, read by the workers
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, values.size(), 1000),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        for (std::size_t i = r.begin(); i < r.end(); ++i) values[i] += addend[i % 1000];
                      });
  }
  long sum = 0;
  for (int v : values) sum += v;

  tbb::flow::graph g;
  std::atomic<long> total{0};
  tbb::flow::function_node<Message, Message> first(g, tbb::flow::unlimited, [](Message m) {
    (*m.data)[0] += m.id;
    return m;
  });
  tbb::flow::function_node<Message> second(g, 1, [&](const Message& m) { total += (*m.data)[0]; });
  tbb::flow::make_edge(first, second);
  for (int i = 0; i < 200; ++i) first.try_put(Message{std::make_shared<std::vector<int>>(10, i), i});
  g.wait_for_all();

  const long want_sum = 100000L * (1 + 190), want_total = 2L * (199 * 200 / 2);
  if (sum != want_sum || total != want_total) {
    std::fprintf(stderr, "wrong sums: %ld (want %ld), %ld (want %ld)\n", sum, want_sum, total.load(), want_total);
    return 1;
  }
  std::puts("TBB hand-offs: no ThreadSanitizer report");
  return 0;
}
