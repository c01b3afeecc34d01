// rehap-sim's batch mode; see batch.hpp.
#include "batch.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <stdexcept>
#include <type_traits>

#include "device/device.hpp"
#include "protocol/frame.hpp"
#include "protocol/host_sender.hpp"
#include "protocol/messages.hpp"
#include "device_inbox.hpp"
#include "fault_schedule.hpp"
#include "safety/faults.hpp"
#include "sim_rig.hpp"

namespace rehap::sim {

using nlohmann::json;

namespace {

[[noreturn]] void bad(const std::string& what) { throw std::runtime_error("scenario: " + what); }

LinkLimitsSpec parse_limits(const json& j, LinkLimitsSpec base) {
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it.key() == "min_deg") base.min_deg = it.value().get<float>();
    else if (it.key() == "max_deg") base.max_deg = it.value().get<float>();
    else if (it.key() == "max_speed_deg_s") base.max_speed_deg_s = it.value().get<float>();
    else bad("unknown limits field \"" + it.key() + "\"");
  }
  return base;
}

const char* state_name(DeviceState s) {
  switch (s) {
    case DeviceState::kBoot: return "BOOT";
    case DeviceState::kLocked: return "LOCKED";
    case DeviceState::kIdle: return "IDLE";
    case DeviceState::kRunning: return "RUNNING";
    case DeviceState::kHeld: return "HELD";
    case DeviceState::kFault: return "FAULT";
  }
  return "?";
}


}  // namespace

Scenario parse_scenario(const json& j) {
  if (!j.is_object()) bad("the top level must be an object");
  Scenario s;
  static const std::vector<std::string> known = {
      "name", "routine", "segments", "start", "patient", "controller", "plant", "plant_file", "limits",
      "resistance_sensitivity", "faults", "seed", "boot_id", "settle_s", "tail_s", "max_sim_s", "sample_s",
      "send_segments", "routine_limits", "safety"};
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (!it.key().empty() && it.key()[0] == '_') continue;
    if (std::find(known.begin(), known.end(), it.key()) == known.end()) bad("unknown field \"" + it.key() + "\"");
  }
  s.name = j.value("name", std::string());
  if (j.contains("routine") && !j.contains("segments")) {
    bad("\"routine\" needs compiling: run device/sim/run_batch.py, which compiles it with rehap_routines "
        "and passes the segments here");
  }
  if (j.contains("segments")) {
    for (const json& g : j.at("segments")) {
      ScenarioSegment seg;
      seg.duration_ms = g.at("duration_ms").get<uint32_t>();
      seg.femur_start_deg = g.at("femur_start_deg").get<float>();
      seg.femur_end_deg = g.at("femur_end_deg").get<float>();
      seg.tibia_start_deg = g.at("tibia_start_deg").get<float>();
      seg.tibia_end_deg = g.at("tibia_end_deg").get<float>();
      s.segments.push_back(seg);
    }
  }
  if (j.contains("start")) {
    s.start_femur_deg = j.at("start").value("femur_deg", 0.0);
    s.start_tibia_deg = j.at("start").value("tibia_deg", 0.0);
    s.have_start = true;
  } else if (!s.segments.empty()) {
    s.start_femur_deg = s.segments.front().femur_start_deg;
    s.start_tibia_deg = s.segments.front().tibia_start_deg;
    s.have_start = true;
  }
  if (j.contains("patient")) {
    s.height_m = j.at("patient").value("height_m", s.height_m);
    s.weight_kg = j.at("patient").value("weight_kg", s.weight_kg);
  }
  s.controller = j.value("controller", s.controller);
  if (s.controller != "paper" && s.controller != "rehap") bad("controller must be \"paper\" or \"rehap\"");
  if (j.contains("plant")) {
    for (auto it = j.at("plant").begin(); it != j.at("plant").end(); ++it) {
      if (!it.key().empty() && it.key()[0] == '_') continue;
      s.plant_overrides[it.key()] = it.value().get<double>();
    }
  }
  s.plant_file = j.value("plant_file", std::string());
  if (j.contains("safety")) {
    const json& safety = j.at("safety");
    if (!safety.is_object()) bad("\"safety\" must be an object of SafetyConfig names and numbers");
    for (auto it = safety.begin(); it != safety.end(); ++it) {
      if (!it.value().is_number()) bad("safety \"" + it.key() + "\" must be a number");
      s.safety_overrides[it.key()] = it.value().get<double>();
    }
  }
  if (j.contains("limits")) {
    const json& l = j.at("limits");
    if (l.contains("femur")) s.femur_limits = parse_limits(l.at("femur"), s.femur_limits);
    if (l.contains("tibia")) s.tibia_limits = parse_limits(l.at("tibia"), s.tibia_limits);
  }
  s.resistance_sensitivity = j.value("resistance_sensitivity", s.resistance_sensitivity);
  if (j.contains("faults")) s.faults = parse_fault_schedule(j.at("faults"), true);
  s.seed = j.value("seed", s.seed);
  s.boot_id = j.value("boot_id", s.boot_id);
  s.settle_s = j.value("settle_s", s.settle_s);
  s.tail_s = j.value("tail_s", std::max(s.tail_s, s.settle_s + 0.2));
  s.max_sim_s = j.value("max_sim_s", s.max_sim_s);
  s.sample_s = j.value("sample_s", s.sample_s);
  s.send_segments = j.value("send_segments", s.send_segments);
  if (!(s.sample_s >= 0.0005 && s.sample_s <= 0.1)) bad("sample_s must be in [0.0005, 0.1]");
  return s;
}

PlantParams scenario_plant(const Scenario& scenario, const BatchOptions& options) {
  const std::string file = !options.plant_file_override.empty() ? options.plant_file_override : scenario.plant_file;
  PlantParams p = file.empty() ? PlantParams{} : load_plant_params(file);
  p.set_patient(scenario.height_m, scenario.weight_kg);
  if (scenario.have_start) {
    p.femur_initial_deg = scenario.start_femur_deg;
    p.tibia_initial_deg = scenario.start_tibia_deg;
  }
  apply_overrides(p, scenario.plant_overrides);
  apply_overrides(p, options.extra_overrides);
  validate(p);
  return p;
}

namespace {

// The identify_request's session nonce, where the protocol has one.
template <class T>
auto set_session_nonce(T& request, uint32_t nonce, int) -> decltype(request.session_nonce = nonce, void()) {
  request.session_nonce = nonce;
}
template <class T>
void set_session_nonce(T&, uint32_t, long) {}

// The gateway's side of the line, in miniature: HostSender's reliable
// channel, a frame decoder, credit flow control, heartbeats; what arrives
// is filed in its DeviceInbox.
class BatchHost final : public protocol::FrameSink, public host::DeviceInbox {
 public:
  BatchHost(hal::ByteLink& link, uint8_t first_seq) : link_(link), first_seq_(first_seq) {}

  void write_frame(const uint8_t* frame, size_t length) override {
    link_.write(frame, length);
    last_sent_ms_ = now_ms_;
  }
  uint32_t last_sent_ms() const { return last_sent_ms_; }

  void open(uint32_t now_ms) {
    now_ms_ = now_ms;
    const uint8_t sync = protocol::kSync;
    link_.write(&sync, 1);
    sender_.restart(first_seq_, now_ms);
    protocol::IdentifyRequest request{};
    set_session_nonce(request, 0x9e3779b9u ^ (static_cast<uint32_t>(first_seq_) << 8) ^ 0x5eedu, 0);
    send(request);
  }

  template <class M>
  bool send(const M& m) {
    uint8_t payload[protocol::kMaxPayloadBytes];
    const size_t n = protocol::encode_payload(m, payload, sizeof payload);
    return sender_.send(payload, n, now_ms_, *this);
  }
  bool can_send() const { return !sender_.window_full(); }

  // Reads the line, feeds the sender, keeps what matters.
  void poll(uint32_t now_ms, bool silent) {
    now_ms_ = now_ms;
    uint8_t buffer[512];
    for (;;) {
      const size_t n = link_.read(buffer, sizeof buffer);
      if (n == 0) break;
      for (size_t i = 0; i < n; ++i) {
        for (auto r = decoder_.push(buffer[i]); r != protocol::FrameDecoder::Result::kNeedMore; r = decoder_.poll()) {
          if (r != protocol::FrameDecoder::Result::kFrame) continue;
          const protocol::FrameView f = decoder_.frame();
          handle(f);
        }
      }
    }
    if (silent) return;  // a host that has gone quiet sends nothing at all
    sender_.poll(now_ms, *this);
    if (have_identify && now_ms - last_sent_ms_ >= protocol::kHeartbeatPeriodMs && can_send()) {
      protocol::HostHeartbeat hb;
      hb.host_time_ms = now_ms;
      send(hb);
    }
  }

  // Segments in flight (sent, not yet known to the device's credits).
  void sent_segment() { segment_seqs_.push_back(static_cast<uint8_t>(sender_.next_seq() - 1)); }
  int credits_free() const {
    return have_report ? static_cast<int>(last_report.queue_credits) - static_cast<int>(segment_seqs_.size()) : 0;
  }

  const protocol::HostSenderCounters& counters() const { return sender_.counters(); }
  uint32_t bad_frames() const { return decoder_.counters().errors(); }
  uint8_t next_seq() const { return sender_.next_seq(); }
  const protocol::HostSender& sender() const { return sender_; }

 private:
  void handle(const protocol::FrameView& f) {
    const uint8_t type = protocol::payload_type(f.payload, f.payload_length);
    sender_.on_device_frame(f.seq, type, now_ms_, *this);
    // While opening, identify answers and reports belong to a session the
    // sender has not confirmed yet (an older one's, or a stale answer).
    const bool session_message = type == static_cast<uint8_t>(protocol::MessageType::kIdentifyResponse) ||
                                 type == static_cast<uint8_t>(protocol::MessageType::kStateReport);
    if (sender_.opening() && session_message) return;
    take(f.payload, f.payload_length);
    if (type == static_cast<uint8_t>(protocol::MessageType::kStateReport)) {
      // Segments the device had taken when it wrote this report are in
      // its credits: those before the frame's seq byte.
      while (!segment_seqs_.empty() && static_cast<uint8_t>(f.seq - segment_seqs_.front() - 1u) < 128u) {
        segment_seqs_.pop_front();
      }
    }
  }

  hal::ByteLink& link_;
  uint8_t first_seq_;
  protocol::HostSender sender_;
  protocol::FrameDecoder decoder_;
  uint32_t now_ms_ = 0;
  uint32_t last_sent_ms_ = 0;
  std::deque<uint8_t> segment_seqs_;
};

// Tracking figures of one link.
struct LinkStats {
  double sum_sq = 0.0;
  uint64_t n_motion = 0;
  double max_error = 0.0;
  double peak_speed = 0.0;
  double peak_output = 0.0;
  double steady_max = 0.0;
  double steady_measured_max = 0.0;
  int moves = 0;
  int moves_evaluated = 0;
  bool moving = false;
  bool pending = false;
  double evaluate_at_s = 0.0;
  std::vector<json> move_log;
  double move_target = 0.0;

  void sample(double t, bool now_moving, double ref, double truth, double measured, double speed, double output,
              double settle_s) {
    const double err = std::abs(ref - truth);
    if (now_moving) {
      sum_sq += err * err;
      ++n_motion;
      max_error = std::max(max_error, err);
      if (!moving) {
        ++moves;
        pending = false;  // the previous move did not get to settle
      }
    } else if (moving) {
      pending = true;
      evaluate_at_s = t + settle_s;
      move_target = ref;
    }
    moving = now_moving;
    peak_speed = std::max(peak_speed, std::abs(speed));
    peak_output = std::max(peak_output, std::abs(output));
    if (pending && !now_moving && t >= evaluate_at_s - 1e-9) {
      pending = false;
      ++moves_evaluated;
      steady_max = std::max(steady_max, err);
      steady_measured_max = std::max(steady_measured_max, std::abs(ref - measured));
      move_log.push_back({{"target_deg", move_target}, {"error_deg", ref - truth}});
    }
  }

  json to_json() const {
    return {{"steady_state_error_deg", steady_max},
            {"steady_state_error_measured_deg", steady_measured_max},
            {"rms_error_deg", n_motion ? std::sqrt(sum_sq / static_cast<double>(n_motion)) : 0.0},
            {"max_error_deg", max_error},
            {"peak_speed_deg_s", peak_speed},
            {"peak_output", peak_output},
            {"moves", moves},
            {"moves_evaluated", moves_evaluated},
            {"moves_detail", move_log}};
  }
};

// The scenario's "safety" entries onto the firmware's defaults; the result
// must still be a valid configuration (SafetyConfig::valid()).
void apply_safety_overrides(safety::SafetyConfig& c, const std::map<std::string, double>& overrides) {
  for (const auto& [name, value] : overrides) {
    const auto f = static_cast<float>(value);
    const auto ms = static_cast<uint32_t>(value);
    if (name == "following_min_deg") c.following_min_deg = f;
    else if (name == "following_deg_at_vmax") c.following_deg_at_vmax = f;
    else if (name == "following_time_ms") c.following_time_ms = ms;
    else if (name == "overspeed_factor") c.overspeed_factor = f;
    else if (name == "overspeed_time_ms") c.overspeed_time_ms = ms;
    else if (name == "overspeed_fast_window_ms") c.overspeed_fast_window_ms = ms;
    else if (name == "overspeed_window_ms") c.overspeed_window_ms = ms;
    else if (name == "stall_duty") c.stall_duty = f;
    else if (name == "stall_time_ms") c.stall_time_ms = ms;
    else if (name == "stall_rest_time_ms") c.stall_rest_time_ms = ms;
    else if (name == "runaway_time_ms") c.runaway_time_ms = ms;
    else bad("unknown safety setting \"" + name + "\" (README.md lists them)");
  }
  if (!c.valid()) bad("the \"safety\" settings make an invalid SafetyConfig");
}

}  // namespace

json run_batch(const Scenario& scenario_in, const BatchOptions& options) {
  const auto wall_start = std::chrono::steady_clock::now();
  Scenario scenario = scenario_in;
  if (options.have_seed) scenario.seed = options.seed;
  const PlantParams params = scenario_plant(scenario, options);
  SimRig rig(params, scenario.boot_id, scenario.seed);
  device::DeviceOptions device_options = rig.options();
  apply_safety_overrides(device_options.safety, scenario.safety_overrides);
  rig.start(device_options);

  BatchHost host(rig.host_link(), static_cast<uint8_t>(scenario.seed * 2654435761u >> 7));

  std::FILE* csv = nullptr;
  if (!options.csv_path.empty()) {
    csv = std::fopen(options.csv_path.c_str(), "w");
    if (csv == nullptr) throw std::runtime_error("cannot write " + options.csv_path);
    std::fprintf(csv,
                 "t_s,state,a_ref_deg,a_pos_deg,a_meas_deg,a_output,a_speed_deg_s,b_ref_deg,b_pos_deg,b_meas_deg,"
                 "b_output,b_speed_deg_s,a_ref_speed_deg_s,b_ref_speed_deg_s\n");
  }

  double total_ms = 0.0;
  for (const ScenarioSegment& s : scenario.segments) total_ms += s.duration_ms;
  const double max_sim_s = scenario.max_sim_s > 0.0 ? scenario.max_sim_s : total_ms * 1e-3 + 60.0;

  // The session: identify, configure, unlock.
  protocol::Configure cfg;
  cfg.femur = {scenario.femur_limits.min_deg, scenario.femur_limits.max_deg, scenario.femur_limits.max_speed_deg_s};
  cfg.tibia = {scenario.tibia_limits.min_deg, scenario.tibia_limits.max_deg, scenario.tibia_limits.max_speed_deg_s};
  cfg.controller = scenario.controller == "paper" ? protocol::Controller::kPaper : protocol::Controller::kRehap;
  cfg.patient_height_m = static_cast<float>(scenario.height_m);
  cfg.patient_weight_kg = static_cast<float>(scenario.weight_kg);
  cfg.resistance_sensitivity = scenario.resistance_sensitivity;
  protocol::seal_configure(cfg);

  enum class Phase { kOpening, kConfiguring, kStreaming, kTail, kDone };
  Phase phase = Phase::kOpening;
  size_t next_segment = 0;
  uint32_t last_id = 0;
  double tail_until_s = 0.0;
  double motion_started_s = -1.0;
  FaultSchedule schedule(scenario.faults);

  LinkStats stats[2];
  json states = json::array();
  DeviceState last_state = rig.device().state();
  states.push_back({{"state", state_name(last_state)}, {"time_s", 0.0}});

  const uint64_t step_us = static_cast<uint64_t>(std::llround(scenario.sample_s * 1e6));
  host.open(0);
  std::string end_reason = "max_sim_s";
  while (rig.now_s() < max_sim_s) {
    rig.run_until_us(rig.now_us() + step_us);
    const double t = rig.now_s();
    const uint32_t now_ms = static_cast<uint32_t>(rig.now_us() / 1000u);

    schedule.step(rig, t);
    const bool host_silent = schedule.host_silent();
    host.poll(now_ms, host_silent);

    if (!host_silent) {
      if (phase == Phase::kOpening && host.have_identify) {
        host.send(cfg);
        protocol::Unlock u;
        u.config_crc = cfg.config_crc;
        host.send(u);
        phase = Phase::kConfiguring;
      } else if (phase == Phase::kConfiguring && host.have_report && host.last_report.config_crc == cfg.config_crc &&
                 host.last_report.state == DeviceState::kIdle) {
        phase = Phase::kStreaming;
      }
      if (phase == Phase::kStreaming && scenario.send_segments) {
        while (next_segment < scenario.segments.size() && host.credits_free() > 0 && host.can_send()) {
          const ScenarioSegment& s = scenario.segments[next_segment];
          protocol::QueueSegment q;
          q.segment_id = static_cast<uint32_t>(next_segment + 1);
          q.duration_ms = s.duration_ms;
          q.femur_start_deg = s.femur_start_deg;
          q.femur_end_deg = s.femur_end_deg;
          q.tibia_start_deg = s.tibia_start_deg;
          q.tibia_end_deg = s.tibia_end_deg;
          if (!host.send(q)) break;
          host.sent_segment();
          last_id = q.segment_id;
          ++next_segment;
          if (motion_started_s < 0.0) motion_started_s = t;
        }
      }
    }

    // The end: every segment done (or a fault), then the tail.
    const DeviceState st = rig.device().state();
    if (phase == Phase::kStreaming && next_segment == scenario.segments.size()) {
      const bool finished = (st == DeviceState::kIdle && rig.device().counters().last_completed_segment_id == last_id) ||
                            st == DeviceState::kFault || !scenario.send_segments || scenario.segments.empty();
      if (finished) {
        phase = Phase::kTail;
        tail_until_s = t + scenario.tail_s;
        end_reason = st == DeviceState::kFault ? "fault" : "completed";
      }
    }
    if (phase == Phase::kTail && t >= tail_until_s) {
      phase = Phase::kDone;
    }

    if (std::getenv("REHAP_SIM_DEBUG") != nullptr && now_ms % 50 == 0) {
      std::fprintf(stderr, "t=%.3f state=%s in_flight=%zu rto=%u retx=%u credits=%d\n", t, state_name(st),
                   host.sender().in_flight(), host.sender().rto_ms(), host.counters().retransmissions,
                   host.credits_free());
    }
    if (st != last_state) {
      last_state = st;
      states.push_back({{"state", state_name(st)}, {"time_s", t}});
    }

    // The truth against the device's reference.
    Plant& plant = rig.plant();
    const device::Device& dev = rig.device();
    double ref[2], pos[2], meas[2], out[2], spd[2];
    for (int i = 0; i < 2; ++i) {
      const hal::Link l = i == 0 ? hal::Link::kFemur : hal::Link::kTibia;
      ref[i] = dev.reference_deg(l);
      pos[i] = plant.angle_deg(l);
      meas[i] = dev.measured_deg(l);
      out[i] = rig.bridges_enabled() ? static_cast<double>(rig.commanded_duty(l)) : 0.0;
      spd[i] = plant.speed_deg_s(l);
      const bool moving = std::abs(dev.executor().reference_velocity_deg_s(static_cast<uint8_t>(i))) > 1e-6f;
      // After a fault the reference is the frozen measurement: nothing to score.
      if (st != DeviceState::kFault) stats[i].sample(t, moving, ref[i], pos[i], meas[i], spd[i], out[i], scenario.settle_s);
    }
    if (csv != nullptr) {
      std::fprintf(csv, "%.4f,%s,%.4f,%.4f,%.4f,%.4f,%.3f,%.4f,%.4f,%.4f,%.4f,%.3f,%.3f,%.3f\n", t, state_name(st),
                   ref[0], pos[0], meas[0], out[0], spd[0], ref[1], pos[1], meas[1], out[1], spd[1],
                   static_cast<double>(dev.executor().reference_velocity_deg_s(0)),
                   static_cast<double>(dev.executor().reference_velocity_deg_s(1)));
    }
    if (phase == Phase::kDone) break;
  }
  if (csv != nullptr) std::fclose(csv);

  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  json faults = json::array();
  for (const protocol::FaultRaised& f : host.faults) {
    faults.push_back({{"code", f.fault_code},
                      {"name", safety::fault_name(static_cast<safety::FaultCode>(f.fault_code))},
                      {"time_s", static_cast<double>(f.device_time_us) * 1e-6},
                      {"femur_deg", f.femur_deg},
                      {"tibia_deg", f.tibia_deg}});
  }
  // A fault whose event was lost on a noisy line is still in the device.
  const safety::FaultRecord& latched = rig.device().fault();
  if (faults.empty() && latched.code != safety::FaultCode::kNone) {
    faults.push_back({{"code", static_cast<int>(latched.code)},
                      {"name", safety::fault_name(latched.code)},
                      {"time_s", static_cast<double>(latched.time_us) * 1e-6},
                      {"from", "device (event lost)"}});
  }
  json resist = json::array();
  for (const protocol::ResistanceDetected& r : host.resistances) {
    resist.push_back({{"time_s", static_cast<double>(r.device_time_us) * 1e-6}, {"link_mask", r.link_mask}});
  }
  json rejected = json::array();
  for (const protocol::CommandRejected& r : host.rejected) {
    rejected.push_back({{"time_s", static_cast<double>(r.device_time_us) * 1e-6},
                        {"type", r.rejected_type},
                        {"reason", static_cast<int>(r.reason)},
                        {"detail", r.detail}});
  }
  json completed = json::array();
  for (const protocol::SegmentCompleted& c : host.completed) completed.push_back(c.segment_id);

  // The link figures as the host saw them in the last state report.
  const protocol::StickyCounters dc = host.have_report ? host.last_report.counters : rig.device().counters();
  json result = {
      {"scenario", scenario.name},
      {"controller", scenario.controller},
      {"patient", {{"height_m", scenario.height_m}, {"weight_kg", scenario.weight_kg}}},
      {"seed", scenario.seed},
      {"a", stats[0].to_json()},
      {"b", stats[1].to_json()},
      {"faults", faults},
      {"resistance", resist},
      {"rejected", rejected},
      {"injections", schedule.log()},
      {"states", states},
      {"final_state", state_name(rig.device().state())},
      {"segments_sent", next_segment},
      {"segments_completed", completed},
      {"last_completed_segment_id", rig.device().counters().last_completed_segment_id},
      {"end", end_reason},
      {"link",
       {{"device_bad_frames", dc.bad_frames},
        {"device_naks_sent", dc.naks_sent},
        {"device_frames_accepted", dc.frames_accepted},
        {"device_tx_dropped", dc.tx_dropped},
        {"host_bad_frames", host.bad_frames()},
        {"host_retransmissions", host.counters().retransmissions},
        {"bytes_corrupted", rig.noise().corrupted()},
        {"bytes_dropped", rig.noise().dropped()}}},
      {"overruns", dc.overruns},
      {"motion_started_s", motion_started_s},
      {"host_last_frame_s", static_cast<double>(host.last_sent_ms()) * 1e-3},
      {"sim_time_s", rig.now_s()},
      {"wall_time_s", wall_s},
      {"speed_x_realtime", wall_s > 0.0 ? rig.now_s() / wall_s : 0.0},
  };
  return result;
}

}  // namespace rehap::sim
