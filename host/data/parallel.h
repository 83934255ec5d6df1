#pragma once
// A fixed pool of worker threads and a parallel-for on top of it. Work items must not depend on
// which thread runs them or in what order (results are written to per-item slots), which is
// what keeps the generator and the loader deterministic.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace vkdba::data {

class ThreadPool {
 public:
  explicit ThreadPool(int threads);  // threads < 1 means 1
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  void submit(std::function<void()> task);
  // Blocks until every submitted task has finished.
  void wait_idle();
  int size() const { return static_cast<int>(workers_.size()); }

 private:
  void run();
  std::vector<std::thread> workers_;
  std::deque<std::function<void()>> queue_;
  std::mutex mu_;
  std::condition_variable cv_, idle_cv_;
  int busy_ = 0;
  bool stop_ = false;
};

// Calls fn(i) for i in [0, n) on `threads` threads (the caller's among them). The first
// exception thrown by any fn is rethrown here after all threads stop; later items are skipped.
// progress (optional) is called from the calling thread with the number of finished items.
void parallel_for(int64_t n, int threads, const std::function<void(int64_t)>& fn,
                  const std::function<void(int64_t)>& progress = {});

// Number of hardware threads (at least 1).
int hardware_threads();

}  // namespace vkdba::data
