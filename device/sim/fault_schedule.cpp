// Fault injections by simulated time; see fault_schedule.hpp.
#include "fault_schedule.hpp"

#include <algorithm>
#include <stdexcept>

#include "load_profile.hpp"

namespace rehap::sim {

using nlohmann::json;

namespace {

const std::vector<std::string> kFaultTypes = {
    "encoder_stuck", "encoder_lost", "encoder_jump", "motor_stall", "motor_jam", "wire_cut",
    "supply_sag", "patient_resist", "serial_noise", "host_silence", "motor_reversed", "bridge_stuck",
    "estop"};
// Types that act on the whole machine or the line, not on one link.
const std::vector<std::string> kNoLink = {"supply_sag", "serial_noise", "host_silence", "estop"};

[[noreturn]] void bad(size_t index, const std::string& what) {
  throw std::runtime_error("faults[" + std::to_string(index) + "]: " + what);
}

int parse_link(size_t index, const json& v) {
  if (v.is_string()) {
    const std::string s = v.get<std::string>();
    if (s == "a" || s == "femur") return 0;
    if (s == "b" || s == "tibia") return 1;
  }
  bad(index, "link must be \"a\" (femur) or \"b\" (tibia), got " + v.dump());
}

hal::Link link_of(int i) { return i == 0 ? hal::Link::kFemur : hal::Link::kTibia; }

LoadProfile load_profile_of(const FaultInjection& f) {
  LoadProfile p;
  const std::string kind = f.params.value("kind", std::string("resist"));
  p.kind = kind == "fixed" ? LoadProfile::Kind::kFixed : LoadProfile::Kind::kResist;
  if (f.params.contains("profile")) {
    for (const json& pt : f.params.at("profile")) {
      p.points.push_back({f.at_s + pt.at(0).get<double>(), pt.at(1).get<double>()});
    }
  } else {
    const double torque = f.params.value("torque_nm", 10.0);
    const double ramp = f.params.value("ramp_s", 0.1);
    const double hold = f.params.value("hold_s", 1e6);
    p = LoadProfile::pulse(p.kind, f.at_s, ramp, hold, torque);
  }
  return p;
}

}  // namespace

std::vector<FaultInjection> parse_fault_schedule(const json& entries, bool host_side) {
  if (!entries.is_array()) throw std::runtime_error("faults: must be an array of injections");
  std::vector<FaultInjection> out;
  for (size_t k = 0; k < entries.size(); ++k) {
    const json& f = entries[k];
    if (!f.is_object() || !f.contains("type") || !f.at("type").is_string()) bad(k, "needs a \"type\" (a string)");
    FaultInjection fi;
    fi.type = f.at("type").get<std::string>();
    if (fi.type == "jam") fi.type = "motor_jam";
    if (std::find(kFaultTypes.begin(), kFaultTypes.end(), fi.type) == kFaultTypes.end()) {
      bad(k, "unknown fault type \"" + fi.type + "\"");
    }
    if (!host_side && fi.type == "host_silence") {
      bad(k, "host_silence is the batch host's; in real time the host is a real program (stop it instead)");
    }
    try {
      fi.at_s = f.value("at_s", 0.0);
      fi.until_s = f.value("until_s", -1.0);
    } catch (const json::exception&) {
      bad(k, "at_s and until_s must be numbers (seconds)");
    }
    if (f.contains("link")) fi.link = parse_link(k, f.at("link"));
    fi.params = f;
    const bool needs_link = std::find(kNoLink.begin(), kNoLink.end(), fi.type) == kNoLink.end();
    if (needs_link && fi.link < 0) bad(k, "fault \"" + fi.type + "\" needs a \"link\"");
    out.push_back(fi);
  }
  return out;
}

FaultSchedule::FaultSchedule(std::vector<FaultInjection> faults)
    : faults_(std::move(faults)), applied_(faults_.size(), false), removed_(faults_.size(), false) {}

void FaultSchedule::step(SimRig& rig, double t) {
  for (size_t k = 0; k < faults_.size(); ++k) {
    const FaultInjection& f = faults_[k];
    if (!applied_[k] && t >= f.at_s - 1e-9) {
      applied_[k] = true;
      apply(rig, f, true);
      log_.push_back({{"type", f.type}, {"link", f.link < 0 ? json() : json(f.link == 0 ? "a" : "b")}, {"at_s", t}});
    }
    if (applied_[k] && !removed_[k] && f.until_s >= 0.0 && t >= f.until_s - 1e-9) {
      removed_[k] = true;
      apply(rig, f, false);
    }
  }
}

void FaultSchedule::apply(SimRig& rig, const FaultInjection& f, bool on) {
  Plant& plant = rig.plant();
  const hal::Link link = link_of(std::max(0, f.link));
  if (f.type == "encoder_stuck") {
    plant.set_encoder_stuck(link, on);
  } else if (f.type == "encoder_lost" || f.type == "encoder_jump") {
    // Lost edges (or an unplugged encoder's noise): the count jumps; the
    // decoder flags it unless "flag": false.
    if (on) plant.inject_encoder_jump(link, f.params.value("counts", -200), f.params.value("flag", f.type == "encoder_lost"));
  } else if (f.type == "motor_stall" || f.type == "motor_jam") {
    plant.set_jammed(link, on);
  } else if (f.type == "wire_cut") {
    plant.set_wire_cut(link, on);
  } else if (f.type == "supply_sag") {
    plant.set_supply_drop_v(on ? f.params.value("drop_v", 3.0) : 0.0);
  } else if (f.type == "patient_resist") {
    plant.set_patient_load(link, on ? load_profile_of(f) : LoadProfile{});
  } else if (f.type == "serial_noise") {
    const double rate = on ? f.params.value("rate", 0.01) : 0.0;
    const double drop_share = f.params.value("drop_fraction", 0.5);
    const std::string dir = f.params.value("direction", std::string("both"));
    NoisyLink::Rates r{rate * (1.0 - drop_share), rate * drop_share};
    NoisyLink::Rates none{};
    rig.noise().set_rx(dir == "both" || dir == "to_device" ? r : none);
    rig.noise().set_tx(dir == "both" || dir == "to_host" ? r : none);
  } else if (f.type == "host_silence") {
    host_silent_ = on;
  } else if (f.type == "motor_reversed") {
    rig.set_motor_reversed(link, on);
  } else if (f.type == "bridge_stuck") {
    rig.set_bridge_stuck(link, on, f.params.value("duty", 1.0));
  } else if (f.type == "estop") {
    if (on) rig.device().emergency_stop();
  }
}

}  // namespace rehap::sim
