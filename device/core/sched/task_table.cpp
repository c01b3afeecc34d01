// The time-triggered task table; see task_table.hpp.
#include "sched/task_table.hpp"

namespace rehap::sched {

namespace {

// Due when now is at or past release, across the clock's wrap.
inline bool reached(uint32_t now_us, uint32_t at_us) { return static_cast<int32_t>(now_us - at_us) >= 0; }

}  // namespace

TaskConfig default_task_config(Task task) {
  switch (task) {
    case Task::kError: return {"error", 150u, 1u, 2500u};
    case Task::kPd: return {"pd", 2500u, 2u, 0u};
    case Task::kFuzzy: return {"fuzzy", 10000u, 3u, 0u};
    case Task::kTrajectory: return {"trajectory", 25000u, 4u, 0u};
    case Task::kComm: return {"comm", 100000u, 5u, 0u};
  }
  return {"?", 0u, 0u, 0u};
}

uint8_t TaskTable::add(const TaskConfig& config, TaskFunction fn, void* context) {
  if (count_ >= kMaxTasks || config.period_us == 0 || config.priority > kMaxPriority || fn == nullptr) {
    return kInvalid;
  }
  const uint8_t id = static_cast<uint8_t>(count_);
  tasks_[id] = Entry{config, fn, context, 0u, deadline_of(config), TaskStats{}};
  // Insert into the priority order after every task of equal priority.
  size_t at = count_;
  while (at > 0 && order_[at - 1]->config.priority > config.priority) {
    order_[at] = order_[at - 1];
    --at;
  }
  order_[at] = &tasks_[id];
  ++count_;
  if (started_) find_next_release(clock_.now_us());
  return id;
}

bool TaskTable::set_period(uint8_t id, uint32_t period_us) {
  if (id >= count_ || period_us == 0) return false;
  tasks_[id].config.period_us = period_us;
  tasks_[id].deadline_us = deadline_of(tasks_[id].config);
  if (period_us < quiet_us_) quiet_us_ = period_us;
  if (tasks_[id].deadline_us < quiet_us_) quiet_us_ = tasks_[id].deadline_us;
  return true;
}

void TaskTable::start() {
  const uint32_t now = clock_.now_us();
  quiet_us_ = UINT32_MAX;
  for (size_t i = 0; i < count_; ++i) {
    tasks_[i].release_us = now;
    if (tasks_[i].config.period_us < quiet_us_) quiet_us_ = tasks_[i].config.period_us;
    if (tasks_[i].deadline_us < quiet_us_) quiet_us_ = tasks_[i].deadline_us;
  }
  last_poll_us_ = now;
  next_release_us_ = now;
  started_ = true;
  missed_last_poll_ = false;
}

void TaskTable::find_next_release(uint32_t now_us) {
  // Releases lie within half the clock's range of now (periods are far
  // shorter), so signed differences order them across the wrap.
  int32_t soonest = INT32_MAX;
  for (size_t i = 0; i < count_; ++i) {
    const int32_t d = static_cast<int32_t>(tasks_[i].release_us - now_us);
    if (d < soonest) soonest = d;
  }
  next_release_us_ = now_us + static_cast<uint32_t>(soonest);
}

void TaskTable::record_miss(Entry& e, uint32_t count) {
  e.stats.misses += count;
  total_misses_ += count;
  missed_last_poll_ = true;
  overrun_flag_ = true;
}

uint8_t TaskTable::poll() {
  missed_last_poll_ = false;
  if (!started_) return 0;
  const uint32_t now = clock_.now_us();
  last_poll_us_ = now;
  // Nothing released yet. all_deadlines_met() stays right: every pending
  // release is after now, so its deadline is more than quiet_us_ away.
  if (!reached(now, next_release_us_)) return 0;
  // One clock read per task: a task starts when the one before it ended.
  uint32_t start = now;
  uint8_t ran = 0;
  // The earliest release after this poll, found on the same pass (signed
  // differences from now order releases across the clock's wrap).
  int32_t soonest = INT32_MAX;
  for (size_t k = 0; k < count_; ++k) {
    Entry& e = *order_[k];
    if (reached(now, e.release_us)) {
      const uint32_t period = e.config.period_us;
      const uint32_t deadline = e.deadline_us;

      const uint32_t lag = start - e.release_us;
      e.fn(e.context);
      const uint32_t end = clock_.now_us();
      ++ran;

      e.stats.runs += 1;
      e.stats.last_start_lag_us = lag;
      e.stats.last_run_us = end - start;
      if (e.stats.last_run_us > e.stats.worst_run_us) e.stats.worst_run_us = e.stats.last_run_us;
      // One miss for this release if it started late or ended late.
      if (lag > deadline || end - e.release_us > deadline) record_miss(e, 1u);

      // Next release on the grid. Releases the table slept through (those
      // whose successor was already due when this run ended) are skipped,
      // not run in a burst, and each counts as missed.
      e.release_us += period;
      const uint32_t overdue = end - e.release_us;
      if (reached(end, e.release_us) && overdue >= period) {
        const uint32_t skipped = overdue / period;
        record_miss(e, skipped);
        e.release_us += skipped * period;
      }
      start = end;
    }
    const int32_t d = static_cast<int32_t>(e.release_us - now);
    if (d < soonest) soonest = d;
  }
  next_release_us_ = now + static_cast<uint32_t>(soonest);
  return ran;
}

bool TaskTable::all_deadlines_met() const {
  if (missed_last_poll_) return false;
  if (!started_) return true;
  const uint32_t now = clock_.now_us();
  // After a poll without a miss every pending release's deadline lies at
  // least the shortest period or deadline after that poll began (a task
  // that ran met its deadline and moved a period on; one that did not run
  // was not yet released). Within that window nothing can be overdue, so
  // the scan below is needed only when polls are far apart.
  if (now - last_poll_us_ <= quiet_us_) return true;
  for (size_t i = 0; i < count_; ++i) {
    const Entry& e = tasks_[i];
    if (reached(now, e.release_us) && now - e.release_us > e.deadline_us) return false;
  }
  return true;
}


uint32_t TaskTable::us_until_next_release() const {
  if (!started_ || count_ == 0) return 0;
  const uint32_t now = clock_.now_us();
  return reached(now, next_release_us_) ? 0u : next_release_us_ - now;
}

}  // namespace rehap::sched
