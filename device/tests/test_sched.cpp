// The time-triggered task table, driven by a fake clock.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "sched/task_table.hpp"

namespace {

using rehap::sched::Task;
using rehap::sched::TaskConfig;
using rehap::sched::TaskTable;

class FakeClock : public rehap::hal::Clock {
 public:
  uint32_t now_us() const override { return now; }
  uint32_t now = 0;
};

// A task that logs its name and takes `cost_us` of fake time.
struct Probe {
  FakeClock* clock;
  std::vector<std::string>* log;
  const char* name;
  uint32_t cost_us;
  static void run(void* self) {
    auto* p = static_cast<Probe*>(self);
    p->log->push_back(p->name);
    p->clock->now += p->cost_us;
  }
};

struct Fixture : ::testing::Test {
  FakeClock clock;
  TaskTable table{clock};
  std::vector<std::string> log;
  Probe probes[TaskTable::kMaxTasks + 1];

  uint8_t add(const TaskConfig& config, uint32_t cost_us = 0) {
    const size_t i = table.size();
    probes[i] = Probe{&clock, &log, config.name, cost_us};
    return table.add(config, &Probe::run, &probes[i]);
  }
  void add_paper_table() {
    for (uint8_t t = 0; t < rehap::sched::kDefaultTaskCount; ++t) {
      add(rehap::sched::default_task_config(static_cast<Task>(t)));
    }
  }
  // Polls every `step_us` until `until_us`.
  void run_until(uint32_t until_us, uint32_t step_us) {
    while (clock.now < until_us) {
      table.poll();
      clock.now += step_us;
    }
  }
};

using TaskTableTest = Fixture;

TEST_F(TaskTableTest, DefaultsAreThePapersTable6) {
  const uint32_t periods[] = {150u, 2500u, 10000u, 25000u, 100000u};
  for (uint8_t t = 0; t < 5; ++t) {
    const TaskConfig c = rehap::sched::default_task_config(static_cast<Task>(t));
    EXPECT_EQ(c.period_us, periods[t]);
    EXPECT_EQ(c.priority, t + 1);
  }
}

TEST_F(TaskTableTest, RunsCoincidingTasksInPriorityOrderLowNumberFirst) {
  // Added in reverse to prove the order comes from priority, not add order.
  for (int t = 4; t >= 0; --t) add(rehap::sched::default_task_config(static_cast<Task>(t)));
  table.start();
  EXPECT_EQ(table.poll(), 5);
  EXPECT_EQ(log, (std::vector<std::string>{"error", "pd", "fuzzy", "trajectory", "comm"}));
}

TEST_F(TaskTableTest, ReleasesEachTaskOnItsPeriod) {
  add_paper_table();
  table.start();
  run_until(100000, 10);  // 100 ms in 10 us steps
  EXPECT_EQ(table.stats(0).runs, 667u);  // 0, 150, ..., 99900
  EXPECT_EQ(table.stats(1).runs, 40u);
  EXPECT_EQ(table.stats(2).runs, 10u);
  EXPECT_EQ(table.stats(3).runs, 4u);
  EXPECT_EQ(table.stats(4).runs, 1u);
  EXPECT_TRUE(table.all_deadlines_met());
  EXPECT_EQ(table.total_misses(), 0u);
  EXPECT_FALSE(table.overrun_flag());
}

TEST_F(TaskTableTest, ReleaseGridDoesNotDriftWithLatePolls) {
  add({"pd", 2500u, 2u, 0u});
  table.start();
  // Poll every 700 us: each run is up to 700 us late but the grid holds.
  run_until(250000, 700);
  EXPECT_EQ(table.stats(0).runs, 100u);
  EXPECT_EQ(table.total_misses(), 0u);
}

TEST_F(TaskTableTest, CommPeriodIsConfigurableTo10ms) {
  add_paper_table();
  EXPECT_TRUE(table.set_period(4, 10000u));
  table.start();
  run_until(100000, 10);
  EXPECT_EQ(table.stats(4).runs, 10u);
}

TEST_F(TaskTableTest, TaskRunningPastItsPeriodIsCountedAndFlagged) {
  add({"pd", 2500u, 2u, 0u}, 3000u);  // takes longer than its period
  table.start();
  table.poll();
  EXPECT_EQ(table.stats(0).misses, 1u);
  EXPECT_FALSE(table.all_deadlines_met());
  EXPECT_TRUE(table.overrun_flag());
  EXPECT_EQ(table.stats(0).worst_run_us, 3000u);
}

TEST_F(TaskTableTest, TaskStartingAfterItsDeadlineIsCounted) {
  add({"comm", 100000u, 5u, 0u}, 0u);
  add({"pd", 2500u, 2u, 1000u}, 0u);
  table.start();
  table.poll();
  clock.now = 2500u + 1200u;  // pd's second release is 1.2 ms old: late
  table.poll();
  EXPECT_EQ(table.stats(1).misses, 1u);
  EXPECT_EQ(table.stats(1).last_start_lag_us, 1200u);
  EXPECT_EQ(table.stats(0).misses, 0u);
}

TEST_F(TaskTableTest, SlowLowPriorityTaskMakesTheNextOneLateAndSaysWho) {
  add({"pd", 2500u, 2u, 0u}, 100u);
  add({"comm", 10000u, 5u, 0u}, 2600u);  // hogs the CPU past pd's release
  table.start();
  table.poll();  // pd at 0..100, comm 100..2700
  EXPECT_EQ(table.total_misses(), 0u);
  table.poll();  // pd released at 2500 runs at 2700: within its deadline
  EXPECT_EQ(table.stats(0).misses, 0u);
  EXPECT_EQ(table.stats(0).last_start_lag_us, 200u);
}

TEST_F(TaskTableTest, SkippedReleasesEachCountAsMissed) {
  add({"pd", 2500u, 2u, 0u});
  table.start();
  table.poll();            // release 0
  clock.now = 10100u;      // slept through 2500, 5000, 7500; 10000 is due
  table.poll();            // runs the 2500 release late (miss) and skips 2
  EXPECT_EQ(table.stats(0).misses, 1u + 2u);
  clock.now = 10200u;
  table.poll();            // the 10000 release, on the grid again
  EXPECT_EQ(table.stats(0).runs, 3u);
  EXPECT_EQ(table.stats(0).misses, 3u);
  clock.now = 12500u;
  table.poll();
  EXPECT_TRUE(table.all_deadlines_met());
}

TEST_F(TaskTableTest, AllDeadlinesMetRecoversAfterOneGlitchButFlagStaysSticky) {
  add({"pd", 2500u, 2u, 0u});
  table.start();
  table.poll();
  clock.now = 5100u;  // second release missed
  table.poll();
  EXPECT_FALSE(table.all_deadlines_met());
  clock.now = 7500u;
  table.poll();
  EXPECT_TRUE(table.all_deadlines_met());  // the watchdog can be kicked again
  EXPECT_TRUE(table.overrun_flag());       // the supervisor still sees it
  table.clear_overrun_flag();
  EXPECT_FALSE(table.overrun_flag());
}

TEST_F(TaskTableTest, OverdueTaskFailsTheWatchdogQueryEvenBeforeItRuns) {
  add({"pd", 2500u, 2u, 0u});
  table.start();
  table.poll();
  clock.now = 2500u + 2600u;  // the pending release is past its deadline
  EXPECT_FALSE(table.all_deadlines_met());
}

TEST_F(TaskTableTest, SurvivesTheClockWrap) {
  clock.now = 0xFFFFF000u;
  add({"pd", 2500u, 2u, 0u});
  table.start();
  for (uint32_t t = 0; t < 100000u; t += 50u) {
    clock.now = 0xFFFFF000u + t;  // wraps past zero after 4096 us
    table.poll();
  }
  EXPECT_EQ(table.stats(0).runs, 40u);
  EXPECT_EQ(table.total_misses(), 0u);
}

TEST_F(TaskTableTest, RejectsBadTasksAndAFullTable) {
  EXPECT_EQ(table.add({"zero", 0u, 1u, 0u}, &Probe::run, nullptr), TaskTable::kInvalid);
  EXPECT_EQ(table.add({"prio", 100u, 6u, 0u}, &Probe::run, nullptr), TaskTable::kInvalid);
  EXPECT_EQ(table.add({"nofn", 100u, 1u, 0u}, nullptr, nullptr), TaskTable::kInvalid);
  for (size_t i = 0; i < TaskTable::kMaxTasks; ++i) EXPECT_NE(add({"t", 1000u, 1u, 0u}), TaskTable::kInvalid);
  EXPECT_EQ(add({"t", 1000u, 1u, 0u}), TaskTable::kInvalid);
}

TEST_F(TaskTableTest, NothingRunsBeforeStart) {
  add({"pd", 2500u, 2u, 0u});
  EXPECT_EQ(table.poll(), 0);
  EXPECT_TRUE(table.all_deadlines_met());
}

TEST_F(TaskTableTest, TellsHowLongUntilTheNextRelease) {
  add({"pd", 2500u, 2u, 0u});
  add({"fuzzy", 10000u, 3u, 0u});
  table.start();
  EXPECT_EQ(table.us_until_next_release(), 0u);
  table.poll();
  clock.now = 1000u;
  EXPECT_EQ(table.us_until_next_release(), 1500u);
}

}  // namespace
