// rehap-sim: the firmware core against the plant model, over a real serial
// link (--pty, --tcp) in real time, or in batch (--batch SCENARIO.json).
// README.md beside this file is the manual.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <random>
#include <string>

#include <nlohmann/json.hpp>

#include "batch.hpp"
#include "plant_params.hpp"
#include "realtime.hpp"

namespace {

// Each device costs two descriptors (a TCP listener and its client, or a
// pty's two ends): far below the usual 1024 limit.
constexpr uint64_t kMaxDevices = 256;

const char* kUsage =
    "usage: rehap-sim (--pty | --tcp [HOST:]PORT) [options]      real time, serving the protocol\n"
    "       rehap-sim --batch SCENARIO.json [--csv FILE] [options] lockstep, one JSON result\n"
    "options:\n"
    "  --plant FILE          plant file (JSON; default: the compiled defaults = device/sim/plant_default.json)\n"
    "  --set NAME=VALUE      override one plant parameter (repeatable)\n"
    "  --height-m H          patient's height (real time; batch: overrides the scenario)\n"
    "  --weight-kg M         patient's weight\n"
    "  --seed N              random seed (noise; batch: overrides the scenario's); device i: N + i\n"
    "  --boot-id N           boot id reported by identify (default: random); device i (from 0) reports N + i\n"
    "  --devices N           real time: N independent devices in this one process, each its own pty or TCP\n"
    "                        listener (PORT 0: a free one each, else PORT + i), printed one line each, in order\n"
    "  --noise RATE          serial noise per byte, both directions (real time)\n"
    "  --speed X             simulated seconds per wall second (real time; default 1)\n"
    "  --duration S          stop after S simulated seconds (real time; default: until SIGINT/SIGTERM)\n"
    "  --faults FILE         real time, one device: fault injections by simulated time (a JSON array, as a\n"
    "                        scenario's \"faults\")\n"
    "  --csv FILE            batch: write the time series\n";

[[noreturn]] void usage_error(const std::string& what) {
  std::fprintf(stderr, "rehap-sim: %s\n%s", what.c_str(), kUsage);
  std::exit(2);
}

double to_double(const std::string& flag, const std::string& v) {
  try {
    size_t used = 0;
    const double d = std::stod(v, &used);
    if (used != v.size()) throw std::invalid_argument(v);
    return d;
  } catch (const std::exception&) {
    usage_error(flag + " needs a number, got \"" + v + "\"");
  }
}

uint64_t to_uint(const std::string& flag, const std::string& v) {
  try {
    size_t used = 0;
    const unsigned long long n = std::stoull(v, &used, 0);
    if (used != v.size()) throw std::invalid_argument(v);
    return n;
  } catch (const std::exception&) {
    usage_error(flag + " needs a whole number, got \"" + v + "\"");
  }
}

}  // namespace

int main(int argc, char** argv) {
  rehap::sim::RealtimeOptions rt;
  rehap::sim::BatchOptions batch;
  std::string batch_path;
  std::string plant_file;
  std::map<std::string, double> overrides;
  double height_m = -1.0;
  double weight_kg = -1.0;
  bool have_boot_id = false;
  bool have_devices = false;
  std::string faults_path;

  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage_error(a + " needs a value");
      return argv[++i];
    };
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "--pty") {
      rt.pty = true;
    } else if (a == "--tcp") {
      const std::string v = value();
      rt.tcp = true;
      const size_t colon = v.rfind(':');
      if (colon != std::string::npos) {
        rt.tcp_host = v.substr(0, colon);
        rt.tcp_port = static_cast<uint16_t>(to_uint(a, v.substr(colon + 1)));
      } else {
        rt.tcp_port = static_cast<uint16_t>(to_uint(a, v));
      }
      if (rt.tcp_host.empty() || rt.tcp_host == "localhost") rt.tcp_host = "127.0.0.1";
    } else if (a == "--batch") {
      batch_path = value();
    } else if (a == "--csv") {
      batch.csv_path = value();
    } else if (a == "--plant") {
      plant_file = value();
    } else if (a == "--set") {
      const std::string v = value();
      const size_t eq = v.find('=');
      if (eq == std::string::npos || eq == 0) usage_error("--set needs NAME=VALUE, got \"" + v + "\"");
      overrides[v.substr(0, eq)] = to_double(a, v.substr(eq + 1));
    } else if (a == "--height-m") {
      height_m = to_double(a, value());
    } else if (a == "--weight-kg") {
      weight_kg = to_double(a, value());
    } else if (a == "--seed") {
      rt.seed = to_uint(a, value());
      batch.seed = rt.seed;
      batch.have_seed = true;
    } else if (a == "--boot-id") {
      rt.boot_id = static_cast<uint32_t>(to_uint(a, value()));
      have_boot_id = true;
    } else if (a == "--noise") {
      rt.noise_rate = to_double(a, value());
    } else if (a == "--speed") {
      rt.speed = to_double(a, value());
      if (!(rt.speed > 0.0)) usage_error("--speed must be positive");
    } else if (a == "--duration") {
      rt.duration_s = to_double(a, value());
    } else if (a == "--devices") {
      const uint64_t n = to_uint(a, value());
      if (n < 1 || n > kMaxDevices) {
        usage_error("--devices needs 1.." + std::to_string(kMaxDevices) + ", got " + std::to_string(n));
      }
      rt.devices = static_cast<size_t>(n);
      have_devices = true;
    } else if (a == "--faults") {
      faults_path = value();
    } else {
      usage_error("unknown argument \"" + a + "\"");
    }
  }

  try {
    if (!batch_path.empty()) {
      if (rt.pty || rt.tcp) usage_error("--batch runs alone: no --pty or --tcp");
      if (have_devices) usage_error("--devices is for real time: a batch runs one scenario on one device");
      if (!faults_path.empty()) usage_error("--faults is for real time: a batch scenario has its own \"faults\"");
      std::ifstream in(batch_path);
      if (!in) throw std::runtime_error("cannot read " + batch_path);
      nlohmann::json j = nlohmann::json::parse(in);
      if (height_m > 0.0) j["patient"]["height_m"] = height_m;
      if (weight_kg > 0.0) j["patient"]["weight_kg"] = weight_kg;
      if (have_boot_id) j["boot_id"] = rt.boot_id;
      rehap::sim::Scenario scenario = rehap::sim::parse_scenario(j);
      batch.plant_file_override = plant_file;
      batch.extra_overrides = overrides;
      const nlohmann::json result = rehap::sim::run_batch(scenario, batch);
      std::cout << result.dump() << std::endl;
      return 0;
    }
    if (rt.pty == rt.tcp) usage_error("choose one link: --pty or --tcp [HOST:]PORT (or --batch)");
    rehap::sim::PlantParams params =
        plant_file.empty() ? rehap::sim::PlantParams{} : rehap::sim::load_plant_params(plant_file);
    if (height_m > 0.0) params.patient_height_m = height_m;
    if (weight_kg > 0.0) params.patient_weight_kg = weight_kg;
    rehap::sim::apply_overrides(params, overrides);
    rehap::sim::validate(params);
    if (!faults_path.empty()) {
      if (rt.devices > 1) {
        usage_error("--faults with --devices " + std::to_string(rt.devices) +
                    ": a fault schedule is for one device; run the device with faults in a rehap-sim of its own");
      }
      std::ifstream in(faults_path);
      if (!in) throw std::runtime_error("cannot read " + faults_path);
      rt.faults = rehap::sim::parse_fault_schedule(nlohmann::json::parse(in), false);
    }
    if (!have_boot_id) {
      // Random, and so that none of the devices' boot ids (base + i) is 0.
      std::random_device rd;
      const uint32_t room = UINT32_MAX - static_cast<uint32_t>(rt.devices - 1);
      rt.boot_id = static_cast<uint32_t>(rd() ^ (rd() << 16)) % room;
      if (rt.boot_id == 0) rt.boot_id = 1;
    }
    return rehap::sim::run_realtime(params, rt);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rehap-sim: %s\n", e.what());
    return 1;
  }
}
