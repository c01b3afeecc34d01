// Both controllers for one link, in static storage, and the switch between
// them: the device holds one LinkControllers per link and asks for the
// controller the run selected. Switching resets the newcomer, so no state
// leaks from a previous run or the other controller.
#pragma once

#include "control/controller.hpp"
#include "control/paper_fuzzy_pd.hpp"
#include "control/rehap_pid.hpp"
#include "hal/hardware.hpp"

namespace rehap::control {

class LinkControllers {
 public:
  explicit LinkControllers(hal::Link link)
      : paper_(link == hal::Link::kFemur ? PaperFuzzyPd::femur_defaults() : PaperFuzzyPd::tibia_defaults()),
        rehap_(link == hal::Link::kFemur ? RehapPid::femur_defaults() : RehapPid::tibia_defaults()) {}

  // Selects the controller for the next run and resets it.
  Controller& select(ControllerKind kind) {
    active_ = kind;
    Controller& c = active();
    c.reset();
    return c;
  }
  Controller& active() {
    return active_ == ControllerKind::kPaper ? static_cast<Controller&>(paper_) : rehap_;
  }
  ControllerKind active_kind() const { return active_; }

  PaperFuzzyPd& paper() { return paper_; }
  const PaperFuzzyPd& paper() const { return paper_; }
  RehapPid& rehap() { return rehap_; }

 private:
  PaperFuzzyPd paper_;
  RehapPid rehap_;
  ControllerKind active_ = ControllerKind::kRehap;
};

}  // namespace rehap::control
