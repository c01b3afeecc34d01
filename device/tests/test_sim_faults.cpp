// rehap-sim's fault injection against the firmware's fault detectors: each
// fault is injected through the plant (or the wiring, or the serial line)
// into a running job, the unchanged Device is driven through the real
// protocol (run_batch), and the detection is checked against its documented
// threshold (device/FAULTS.md). Latencies are printed for the record.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "batch.hpp"

using nlohmann::json;
using rehap::sim::parse_scenario;
using rehap::sim::run_batch;

namespace {

constexpr double kPd = 0.0025;    // PD period: every monitor runs once per period
constexpr double kHostStep = 0.001;  // the batch host's (and the injections') grid

// A femur lift 0 -> 40 deg at the default safe speed (10 deg/s peak), the
// knee straight, 1.65 m / 60 kg; faults are injected 3 s in, mid-move.
json lift(json faults, double speed_limit = 10.0, int duration_ms = 10500) {
  return {{"name", "femur lift"},
          {"segments", json::array({{{"duration_ms", duration_ms}, {"femur_start_deg", 0}, {"femur_end_deg", 40},
                                     {"tibia_start_deg", 0}, {"tibia_end_deg", 0}}})},
          {"patient", {{"height_m", 1.65}, {"weight_kg", 60}}},
          {"limits", {{"femur", {{"min_deg", -5}, {"max_deg", 115}, {"max_speed_deg_s", speed_limit}}},
                      {"tibia", {{"min_deg", -10}, {"max_deg", 135}, {"max_speed_deg_s", speed_limit}}}}},
          {"controller", "rehap"},
          {"faults", faults},
          {"max_sim_s", duration_ms * 1e-3 + 3.0},
          {"seed", 7}};
}

json run(const json& scenario, const std::string& csv = "") {
  rehap::sim::BatchOptions o;
  o.csv_path = csv;
  return run_batch(parse_scenario(scenario), o);
}

double first_fault_time(const json& r, const std::string& name) {
  if (r["faults"].empty()) return -1.0;
  EXPECT_EQ(r["faults"][0]["name"], name) << r["faults"].dump();
  return r["faults"][0]["time_s"].get<double>();
}

// Latency from injection to the fault event, with a line for the record.
double latency(const json& r, const std::string& name, double at_s) {
  const double t = first_fault_time(r, name);
  EXPECT_GT(t, 0.0) << "no fault raised; expected " << name;
  std::printf("[ latency  ] %-20s %.1f ms after injection\n", name.c_str(), (t - at_s) * 1e3);
  return t - at_s;
}

struct Row {
  double t, ref, meas, speed, ref_speed;
};
std::vector<Row> femur_series(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  std::vector<Row> rows;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string cell;
    std::vector<std::string> c;
    while (std::getline(ss, cell, ',')) c.push_back(cell);
    rows.push_back({std::stod(c[0]), std::stod(c[2]), std::stod(c[4]), std::stod(c[6]), std::stod(c[12])});
  }
  return rows;
}

std::string temp_csv(const char* name) { return std::string(::testing::TempDir()) + name; }

}  // namespace

TEST(SimFaults, NoFaultWithoutInjection) {
  const json r = run(lift(json::array()));
  EXPECT_TRUE(r["faults"].empty()) << r["faults"].dump();
  EXPECT_EQ(r["last_completed_segment_id"], 1);
  EXPECT_EQ(r["overruns"], 0);
}

// An encoder that freezes while the link moves: the link goes on moving
// but the firmware sees it stopped under load, so the stall monitor trips
// (duty >= 30 % with <= 2 counts for 200 ms): no later than 200 ms plus a
// PD period after the count froze.
TEST(SimFaults, StuckEncoderIsCaughtAsAStallWithin200ms) {
  const json r = run(lift({{{"type", "encoder_stuck"}, {"link", "a"}, {"at_s", 3.0}}}));
  const double l = latency(r, "stall", 3.0);
  EXPECT_LE(l, 0.200 + kPd + kHostStep);
}

// Lost edges flagged by the decoder: encoder_quadrature at the next PD period.
TEST(SimFaults, LostCountsWithTheDecoderFlagFaultWithinOnePdPeriod) {
  const json r = run(lift({{{"type", "encoder_lost"}, {"link", "a"}, {"at_s", 3.0}, {"counts", -40}}}));
  EXPECT_LE(latency(r, "encoder_quadrature", 3.0), kPd + kHostStep);
}

// An unflagged jump no worm-geared link can make: encoder_jump at once.
TEST(SimFaults, ImpossibleCountJumpFaultsWithinOnePdPeriod) {
  const json r = run(lift({{{"type", "encoder_jump"}, {"link", "b"}, {"at_s", 3.0}, {"counts", 200}, {"flag", false}}}));
  EXPECT_LE(latency(r, "encoder_jump", 3.0), kPd + kHostStep);
}

// A jammed gear: the motor pushes, nothing moves: stall after 200 ms.
TEST(SimFaults, JammedJointStallsWithin200ms) {
  const json r = run(lift({{{"type", "motor_jam"}, {"link", "a"}, {"at_s", 3.0}}}));
  const double l = latency(r, "stall", 3.0);
  EXPECT_GE(l, 0.100);  // the window may have begun up to 3 counts (~75 ms here) before
  EXPECT_LE(l, 0.200 + kPd + kHostStep);
}

// A cut motor cable: no torque, the worm holds the leg where it was, the
// controller pushes harder: stall after 200 ms.
TEST(SimFaults, CutMotorWireStallsWithin200ms) {
  const json r = run(lift({{{"type", "wire_cut"}, {"link", "a"}, {"at_s", 3.0}}}));
  EXPECT_LE(latency(r, "stall", 3.0), 0.200 + kPd + kHostStep);
}

// Swapped motor leads: the duty drives the link the wrong way; runaway
// trips 100 ms after duty and velocity disagree (>= 25 %, >= 3 deg/s), the
// velocity estimate (20 ms window) and the link's acceleration adding their
// delay. Run at the envelope's 30 deg/s so overspeed (36 deg/s) stays out.
TEST(SimFaults, ReversedMotorIsARunawayWithinItsWindow) {
  const json r = run(lift({{{"type", "motor_reversed"}, {"link", "a"}, {"at_s", 3.0}}}, 30.0));
  const double l = latency(r, "runaway", 3.0);
  EXPECT_GE(l, 0.100);
  EXPECT_LE(l, 0.100 + 0.020 + 0.060);
}

// A driver stuck at full duty: the link speeds up past 1.2 x v_max (to
// 20 deg/s on this plant); the overspeed monitor trips once the counts have
// proven that for 20 ms. A proof needs one count more than 12 deg/s gives
// over the 20 ms window (or a little more over the 50 ms one), which this
// link reaches about 30 ms after crossing 12 deg/s.
TEST(SimFaults, RunawayDriverTripsOverspeedWithin50msOfCrossing) {
  const std::string csv = temp_csv("sim_overspeed.csv");
  const json r = run(lift({{{"type", "bridge_stuck"}, {"link", "a"}, {"at_s", 3.0}, {"duty", 1.0}}}), csv);
  const double t = first_fault_time(r, "overspeed");
  ASSERT_GT(t, 0.0);
  double crossed = -1.0;
  for (const Row& row : femur_series(csv)) {
    if (row.t >= 3.0 && std::abs(row.speed) > 1.2 * 10.0) {
      crossed = row.t;
      break;
    }
  }
  ASSERT_GT(crossed, 0.0);
  std::printf("[ latency  ] overspeed            %.1f ms after the true speed crossed 12 deg/s\n",
              (t - crossed) * 1e3);
  EXPECT_GE(t - crossed, 0.020 - kHostStep - kPd);
  EXPECT_LE(t - crossed, 0.020 + 0.030 + kPd + kHostStep);
}

// The supply sags 12 -> 8 V during a fast lift (40 deg in 4.5 s, 23 deg/s
// peak, v_max 30): the femur moves on, but falls behind; following error
// trips 100 ms (+ one PD period) after |ref - measured| left its window
// max(4 deg, 8 deg x |v_cmd| / v_max), never before.
TEST(SimFaults, SagThatLeavesTheLinkBehindTripsFollowingErrorAfter100ms) {
  const std::string csv = temp_csv("sim_following.csv");
  const json r = run(lift({{{"type", "supply_sag"}, {"at_s", 1.5}, {"drop_v", 4.0}}}, 30.0, 4500), csv);
  const double t = first_fault_time(r, "following_error");
  ASSERT_GT(t, 0.0);
  double left = -1.0;
  for (const Row& row : femur_series(csv)) {
    if (row.t >= 1.5 && std::abs(row.ref - row.meas) > std::max(4.0, 8.0 * std::abs(row.ref_speed) / 30.0)) {
      left = row.t;
      break;
    }
  }
  ASSERT_GT(left, 0.0);
  std::printf("[ latency  ] following_error      %.1f ms after the error left the 4 deg window\n",
              (t - left) * 1e3);
  EXPECT_GE(t - left, 0.100 - kHostStep - kPd);
  EXPECT_LE(t - left, 0.100 + 2 * kPd + kHostStep);  // seen at the next PD period, tripped at the one after 100 ms
}

// A smaller sag (12 -> 10 V) is ridden out: no fault, the move completes.
TEST(SimFaults, ModestSupplySagIsRiddenOut) {
  const json r = run(lift({{{"type", "supply_sag"}, {"at_s", 3.0}, {"drop_v", 2.0}}}));
  EXPECT_TRUE(r["faults"].empty()) << r["faults"].dump();
  EXPECT_EQ(r["last_completed_segment_id"], 1);
}

// The host stops sending (no heartbeats): HELD 300 ms after its last
// frame, host_silence fault (motors off) at 1 s.
TEST(SimFaults, SilentHostHoldsAt300msAndFaultsAt1s) {
  const json r = run(lift({{{"type", "host_silence"}, {"at_s", 3.0}}}));
  const double last = r["host_last_frame_s"].get<double>();
  EXPECT_LE(last, 3.0);
  EXPECT_GT(last, 2.85);
  double held = -1.0;
  for (const json& s : r["states"]) {
    if (s["state"] == "HELD" && s["time_s"].get<double>() > 2.9) {
      held = s["time_s"].get<double>();
      break;
    }
  }
  ASSERT_GT(held, 0.0) << r["states"].dump();
  const double fault = first_fault_time(r, "host_silence");
  std::printf("[ latency  ] host silence: HELD %.1f ms, fault %.1f ms after the last host frame\n",
              (held - last) * 1e3, (fault - last) * 1e3);
  // The device notices frames in its 2 ms comm task; +1 ms of host grid.
  EXPECT_GE(held - last, 0.300);
  EXPECT_LE(held - last, 0.300 + kPd + 0.002 + kHostStep);
  EXPECT_GE(fault - last, 1.000);
  EXPECT_LE(fault - last, 1.000 + kPd + 0.002 + kHostStep);
}

// A patient resisting the lift (with resistance detection on): not a
// fault, a back-off and a hold.
TEST(SimFaults, ResistingPatientIsMetWithAHoldNotAFault) {
  json s = lift({{{"type", "patient_resist"}, {"link", "a"}, {"at_s", 3.0}, {"kind", "resist"}, {"torque_nm", 60.0}}});
  s["resistance_sensitivity"] = 0.5;
  const json r = run(s);
  ASSERT_FALSE(r["resistance"].empty()) << r.dump();
  EXPECT_TRUE(r["faults"].empty()) << r["faults"].dump();
  EXPECT_EQ(r["final_state"], "HELD");
}

// 1 % of the bytes corrupted or dropped, both ways, for the whole run:
// the reliable channel delivers every segment exactly once and in order,
// no corrupted command is executed (nothing rejected as malformed, the
// same motion as on a clean line), and the line really was bad.
TEST(SimFaults, SerialNoiseExecutesNoCorruptedCommand) {
  json base = lift(json::array());
  base["segments"] = json::array();
  const double ends[] = {20.0, 35.0, 10.0, 25.0};
  double from = 0.0;
  for (double to : ends) {
    base["segments"].push_back({{"duration_ms", 8000}, {"femur_start_deg", from}, {"femur_end_deg", to},
                                {"tibia_start_deg", 0}, {"tibia_end_deg", 0}});
    from = to;
  }
  base["max_sim_s"] = 40.0;
  base["seed"] = 11;
  json noisy = base;
  noisy["faults"] = {{{"type", "serial_noise"}, {"at_s", 0.0}, {"rate", 0.01}}};
  const json clean = run(base);
  const json r = run(noisy);
  EXPECT_TRUE(r["faults"].empty()) << r["faults"].dump();
  EXPECT_TRUE(r["rejected"].empty()) << r["rejected"].dump();
  EXPECT_EQ(r["last_completed_segment_id"], 4);
  EXPECT_EQ(r["final_state"], "IDLE");
  EXPECT_GT(r["link"]["device_bad_frames"].get<int>(), 0);
  EXPECT_GT(r["link"]["host_retransmissions"].get<int>(), 0);
  EXPECT_GT(r["link"]["bytes_corrupted"].get<int>(), 0);
  // Segments completed (as the host heard of them) in order, none twice.
  std::vector<int> ids;
  for (const json& id : r["segments_completed"]) ids.push_back(id.get<int>());
  for (size_t i = 1; i < ids.size(); ++i) EXPECT_LT(ids[i - 1], ids[i]);
  EXPECT_NEAR(r["a"]["moves_detail"].back()["target_deg"].get<double>(),
              clean["a"]["moves_detail"].back()["target_deg"].get<double>(), 1e-6);
}

TEST(SimBatch, IsDeterministicForASeed) {
  json s = lift(json::array());
  s["faults"] = {{{"type", "serial_noise"}, {"at_s", 1.0}, {"rate", 0.005}}};
  json a = run(s);
  json b = run(s);
  for (json* j : {&a, &b}) {
    j->erase("wall_time_s");
    j->erase("speed_x_realtime");
  }
  EXPECT_EQ(a, b);
}

TEST(SimBatch, RefusesAnUncompiledRoutineAndUnknownFields) {
  EXPECT_THROW(parse_scenario(json{{"routine", "a90"}}), std::runtime_error);
  EXPECT_THROW(parse_scenario(json{{"segmnts", json::array()}}), std::runtime_error);
  EXPECT_THROW(parse_scenario(json{{"faults", {{{"type", "gremlins"}, {"at_s", 1}}}}}), std::runtime_error);
}
