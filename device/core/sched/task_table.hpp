// The time-triggered task table (the paper's §3.3, after Giotto [16]).
//
// Each task has a period and a priority; the table releases it every period
// on a fixed grid (release k at start + k * period, so jitter never
// accumulates) and poll() runs every task that is due, in priority order:
// lower number first, as in the paper's Table 6. Tasks are plain function
// pointers with a context pointer, run to completion (no preemption, no
// heap, a fixed-size table). The encoder is read in its interrupt, not here.
//
// Default table (Table 6, encoder row omitted; all periods configurable):
//
//   task        period    priority   deadline
//   error       150 us    1          2.5 ms (see below)
//   pd          2.5 ms    2          = period
//   fuzzy       10 ms     3          = period
//   trajectory  25 ms     4          = period
//   comm        100 ms    5          = period (state reports: set 10-20 ms)
//
// Deadlines. A release is met when its task starts and ends within its
// deadline, counted from the release time (implicit deadline = period).
// A release is missed, and counted for that task, when the task starts
// later than the deadline, runs past it, or is skipped altogether because
// the table fell a whole period behind (each skipped release counts). The
// error task's deadline defaults to one PD period, not 150 us: its only
// consumer is the PD task, and a comm task that takes longer than 150 us
// must not read as a timing fault while the PD still gets fresh errors.
//
// Who reads what:
//   - the safety supervisor reads overrun_flag() (sticky until cleared) and
//     raises task_overrun;
//   - the watchdog is kicked only if all_deadlines_met() after a poll(): no
//     miss during that poll and no task overdue. One glitch skips one kick;
//     a table that keeps missing, or a hung task, lets the watchdog bite;
//   - reports carry the per-task miss counters (monotonic, never reset).
//
// Time is hal::Clock microseconds; all comparisons use unsigned differences,
// so the 71-minute wrap of the clock is harmless.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hal/hardware.hpp"

namespace rehap::sched {

using TaskFunction = void (*)(void* context);

struct TaskConfig {
  const char* name;     // for reports and logs; must outlive the table
  uint32_t period_us;   // > 0
  uint8_t priority;     // 0-5; lower runs first when several are due
  uint32_t deadline_us; // 0 = the period
};

// The paper's tasks, in Table 6 order.
enum class Task : uint8_t { kError = 0, kPd = 1, kFuzzy = 2, kTrajectory = 3, kComm = 4 };
constexpr size_t kDefaultTaskCount = 5;

// Table 6 row for `task` (periods as in the paper; comm at 100 ms).
TaskConfig default_task_config(Task task);

struct TaskStats {
  uint32_t runs;            // releases executed
  uint32_t misses;          // releases late, overrun or skipped
  uint32_t last_start_lag_us;  // start - release, last run
  uint32_t last_run_us;     // duration of the last run
  uint32_t worst_run_us;    // longest run seen
};

class TaskTable {
 public:
  static constexpr size_t kMaxTasks = 8;
  static constexpr uint8_t kMaxPriority = 5;
  static constexpr uint8_t kInvalid = 0xff;

  explicit TaskTable(const hal::Clock& clock) : clock_(clock) {}
  TaskTable(const TaskTable&) = delete;  // holds pointers into itself
  TaskTable& operator=(const TaskTable&) = delete;

  // Adds a task; returns its id (its index in add order), or kInvalid when
  // the table is full, the period is 0, the priority is above 5 or fn is
  // null. Add every task before start().
  uint8_t add(const TaskConfig& config, TaskFunction fn, void* context);

  // Changes a task's period (e.g. comm 100 ms -> 10 ms for state reports);
  // takes effect from its next release. Returns false for a bad id/period.
  bool set_period(uint8_t id, uint32_t period_us);

  // Releases every task now (all phases 0, as the paper's timers start).
  void start();

  // Runs every task due at the current time, in priority order, once each.
  // Returns how many ran. Call it from the main loop as often as possible.
  uint8_t poll();

  // True when the last poll() saw no miss and no task is now overdue.
  bool all_deadlines_met() const;

  // Sticky: set by any miss, cleared only by clear_overrun_flag().
  bool overrun_flag() const { return overrun_flag_; }
  void clear_overrun_flag() { overrun_flag_ = false; }

  size_t size() const { return count_; }
  const TaskConfig& config(uint8_t id) const { return tasks_[id].config; }
  const TaskStats& stats(uint8_t id) const { return tasks_[id].stats; }
  // Sum of every task's misses; kept as they happen (constant time).
  uint32_t total_misses() const { return total_misses_; }
  // Microseconds until the earliest release (0 if one is due): lets a port
  // sleep until then. Constant time.
  uint32_t us_until_next_release() const;

 private:
  struct Entry {
    TaskConfig config;
    TaskFunction fn;
    void* context;
    uint32_t release_us;   // the current (pending) release
    uint32_t deadline_us;  // resolved: config's, or the period
    TaskStats stats;
  };

  static uint32_t deadline_of(const TaskConfig& c) { return c.deadline_us != 0 ? c.deadline_us : c.period_us; }
  void record_miss(Entry& e, uint32_t count);
  void find_next_release(uint32_t now_us);

  const hal::Clock& clock_;
  Entry tasks_[kMaxTasks] = {};
  Entry* order_[kMaxTasks] = {};  // the entries sorted by priority (stable)
  size_t count_ = 0;
  uint32_t last_poll_us_ = 0;       // when the last poll() began
  uint32_t quiet_us_ = 0;           // shortest period or deadline
  // The earliest pending release: a poll before it has nothing to do and
  // returns after one comparison (most polls of a busy-waiting main loop).
  uint32_t next_release_us_ = 0;
  bool started_ = false;
  bool missed_last_poll_ = false;
  bool overrun_flag_ = false;
  uint32_t total_misses_ = 0;
};

}  // namespace rehap::sched
