// The Due hardware layer; see due_hal.h.
#include "due_hal.h"

namespace rehap::due {

DueEncoders encoders;
DueMotors motors;

namespace {

constexpr uint32_t kFemurPwmChannel = 4;  // PWML4 = PC21 = D9
constexpr uint32_t kTibiaPwmChannel = 5;  // PWML5 = PC22 = D8

Tc* decoder_of(hal::Link link) { return link == hal::Link::kFemur ? TC0 : TC2; }

uint32_t pwm_channel_of(hal::Link link) {
  return link == hal::Link::kFemur ? kFemurPwmChannel : kTibiaPwmChannel;
}

uint32_t direction_pin_of(hal::Link link) {
  return link == hal::Link::kFemur ? kFemurDirectionPin : kTibiaDirectionPin;
}

void configure_decoder(Tc* tc) {
  tc->TC_CHANNEL[0].TC_CCR = TC_CCR_CLKDIS;
  tc->TC_CHANNEL[0].TC_CMR = TC_CMR_TCCLKS_XC0;  // counts the decoder's pulses
  // Quadrature decoding with position on channel 0, edges on both phases
  // (x4), and the input filter rejecting glitches shorter than ~(4+1) MCK.
  tc->TC_BMR = TC_BMR_QDEN | TC_BMR_POSEN | TC_BMR_EDGPHA | TC_BMR_MAXFILT(4);
  tc->TC_QIER = TC_QIER_QERR;
  (void)tc->TC_QISR;  // clear anything latched before now
  tc->TC_CHANNEL[0].TC_CCR = TC_CCR_CLKEN | TC_CCR_SWTRG;
}

// The bridge enable straight through the PIO: usable from interrupts.
inline void enable_line_low() {
  const PinDescription& d = g_APinDescription[kBridgeEnablePin];
  d.pPort->PIO_CODR = d.ulPin;
}

inline void drive_low(uint32_t pin) {
  const PinDescription& d = g_APinDescription[pin];
  d.pPort->PIO_CODR = d.ulPin;  // output level low before the driver is on
}

// Output, low, with no high pulse: PIO_OUTPUT_0 writes CODR before OER
// (pinMode(OUTPUT) on the SAM core uses PIO_OUTPUT_1: a high pulse).
inline void output_low(uint32_t pin) {
  const PinDescription& d = g_APinDescription[pin];
  drive_low(pin);
  PIO_Configure(d.pPort, PIO_OUTPUT_0, d.ulPin, PIO_DEFAULT);
}

bool outputs_configured = false;
volatile bool estop_latched = false;

}  // namespace

void safe_outputs() {
  // Enable first: with the bridges off nothing else matters.
  drive_low(kBridgeEnablePin);
  drive_low(kFemurDirectionPin);
  drive_low(kTibiaDirectionPin);
  if (!outputs_configured) {
    // Once: the PWM pins stay plain GPIO outputs, low, until
    // DueMotors::begin() gives them to the PWM controller at duty 0.
    output_low(kBridgeEnablePin);
    output_low(kFemurDirectionPin);
    output_low(kTibiaDirectionPin);
    output_low(kFemurPwmPin);
    output_low(kTibiaPwmPin);
    outputs_configured = true;
  }
  if (PWM->PWM_SR & ((1u << kFemurPwmChannel) | (1u << kTibiaPwmChannel))) {
    PWMC_SetDutyCycle(PWM, kFemurPwmChannel, 0);
    PWMC_SetDutyCycle(PWM, kTibiaPwmChannel, 0);
  }
}

hal::ResetCause reset_cause() {
  switch ((RSTC->RSTC_SR & RSTC_SR_RSTTYP_Msk) >> RSTC_SR_RSTTYP_Pos) {
    case 0:  // general reset: power-on
    case 1:  // backup reset: wake from backup mode, VDDCORE was off
      return hal::ResetCause::kPowerOn;
    case 2:
      return hal::ResetCause::kWatchdog;
    case 3:
      return hal::ResetCause::kSoftware;
    case 4:
      return hal::ResetCause::kUser;
    default:
      return hal::ResetCause::kUnknown;
  }
}

// --- hardware e-stop --------------------------------------------------------

namespace {
void estop_interrupt() {
  motors.cut_from_interrupt();  // the bridges off now; the core follows in loop()
  estop_latched = true;
}
}  // namespace

void estop_begin() {
  pinMode(kEstopPin, INPUT_PULLUP);
  attachInterrupt(digitalPinToInterrupt(kEstopPin), estop_interrupt, RISING);
  if (digitalRead(kEstopPin) == HIGH) estop_interrupt();  // already pressed or cut
}

bool estop_requested() {
  if (digitalRead(kEstopPin) == HIGH) estop_latched = true;
  if (!estop_latched) return false;
  // Latched until the input reads "run" again; the core's FAULT stays
  // latched until the host clears it.
  if (digitalRead(kEstopPin) == LOW) estop_latched = false;
  return true;
}

// --- motor refresh timer ------------------------------------------------------

void refresh_timer_begin() {
  // TC1 block, channel 0 (TC3): MCK / 128 = 656.25 kHz, RC compare every
  // 656 counts, about 1 kHz. Independent of SysTick and of the main loop.
  pmc_enable_periph_clk(ID_TC3);
  TC_Configure(TC1, 0, TC_CMR_WAVE | TC_CMR_WAVSEL_UP_RC | TC_CMR_TCCLKS_TIMER_CLOCK4);
  TC_SetRC(TC1, 0, 656);
  TC1->TC_CHANNEL[0].TC_IER = TC_IER_CPCS;
  TC1->TC_CHANNEL[0].TC_IDR = ~TC_IER_CPCS;
  NVIC_SetPriority(TC3_IRQn, 0);  // above USB and the decoders
  NVIC_EnableIRQ(TC3_IRQn);
  TC_Start(TC1, 0);
}

void watchdog_setup(uint32_t timeout_ms) {
  // The WDT runs from the 32 kHz slow clock / 128: 256 ticks per second,
  // 12-bit counter (16 s at most). WDD = WDV: kicks are allowed any time.
  uint32_t ticks = (timeout_ms * 256u) / 1000u;
  if (ticks < 1u) ticks = 1u;
  if (ticks > 0xfffu) ticks = 0xfffu;
  WDT->WDT_MR = WDT_MR_WDV(ticks) | WDT_MR_WDD(ticks) | WDT_MR_WDRSTEN | WDT_MR_WDDBGHLT | WDT_MR_WDIDLEHLT;
}

uint32_t random_boot_id() {
  pmc_enable_periph_clk(ID_TRNG);
  TRNG->TRNG_CR = TRNG_CR_ENABLE | TRNG_CR_KEY(0x524e47u);
  while ((TRNG->TRNG_ISR & TRNG_ISR_DATRDY) == 0u) {
  }
  uint32_t id = TRNG->TRNG_ODATA;
  TRNG->TRNG_CR = TRNG_CR_KEY(0x524e47u);  // off again
  return id != 0u ? id : 1u;                // 0 reads as "no boot id"
}

// --- encoders -----------------------------------------------------------------

void DueEncoders::begin() {
  pmc_enable_periph_clk(ID_TC0);  // TC0 block, channel 0
  pmc_enable_periph_clk(ID_TC6);  // TC2 block, channel 0
  PIO_Configure(PIOB, PIO_PERIPH_B, PIO_PB25B_TIOA0 | PIO_PB27B_TIOB0, PIO_DEFAULT);
  PIO_Configure(PIOC, PIO_PERIPH_B, PIO_PC25B_TIOA6 | PIO_PC26B_TIOB6, PIO_DEFAULT);
  configure_decoder(TC0);
  configure_decoder(TC2);
  // The decoder's interrupts come on channel 0's line of each block.
  NVIC_EnableIRQ(TC0_IRQn);
  NVIC_EnableIRQ(TC6_IRQn);
}

int32_t DueEncoders::count(hal::Link link) const {
  return static_cast<int32_t>(decoder_of(link)->TC_CHANNEL[0].TC_CV);
}

void DueEncoders::poll_error_flag(hal::Link link) const {
  // QISR clears on read; the flag here is sticky until the next reset.
  if (decoder_of(link)->TC_QISR & TC_QISR_QERR) error_[static_cast<size_t>(link)] = true;
}

bool DueEncoders::quadrature_error(hal::Link link) const {
  poll_error_flag(link);  // also without the interrupt
  return error_[static_cast<size_t>(link)];
}

void DueEncoders::on_interrupt(hal::Link link) { poll_error_flag(link); }

// --- motors -------------------------------------------------------------------

void DueMotors::begin() {
  safe_outputs();
  pmc_enable_periph_clk(ID_PWM);
  PIO_Configure(PIOC, PIO_PERIPH_B, PIO_PC21B_PWML4 | PIO_PC22B_PWML5, PIO_DEFAULT);
  const uint32_t channels[] = {kFemurPwmChannel, kTibiaPwmChannel};
  for (uint32_t ch : channels) {
    PWMC_DisableChannel(PWM, ch);
    // Left-aligned, MCK, polarity as analogWrite() uses on these pins.
    PWMC_ConfigureChannel(PWM, ch, PWM_CMR_CPRE_MCK, 0, 0);
    PWMC_SetPeriod(PWM, ch, static_cast<uint16_t>(kPwmPeriodCounts));
    PWMC_SetDutyCycle(PWM, ch, 0);
    PWMC_EnableChannel(PWM, ch);
  }
  enabled_ = false;
}

void DueMotors::set_duty(hal::Link link, float duty) {
  // NaN and out-of-range duties never reach the bridge.
  if (!(duty >= -1.0f && duty <= 1.0f)) duty = 0.0f;
  const bool up = duty >= 0.0f;
  const float magnitude = up ? duty : -duty;
  const uint32_t counts = static_cast<uint32_t>(magnitude * static_cast<float>(kPwmPeriodCounts) + 0.5f);
  digitalWrite(direction_pin_of(link), up ? HIGH : LOW);
  const uint32_t clamped = counts > kPwmPeriodCounts ? kPwmPeriodCounts : counts;
  PWMC_SetDutyCycle(PWM, pwm_channel_of(link), static_cast<uint16_t>(clamped));
  ticks_since_refresh_ = 0;
  if (cut_) return;  // cut by the refresh timer or the e-stop: only disable() re-arms
  if (!enabled_) {
    digitalWrite(kBridgeEnablePin, HIGH);
    enabled_ = true;
  }
}

void DueMotors::disable() {
  enable_line_low();  // the safety path: first and at once
  PWMC_SetDutyCycle(PWM, kFemurPwmChannel, 0);
  PWMC_SetDutyCycle(PWM, kTibiaPwmChannel, 0);
  enabled_ = false;
  cut_ = false;
}

void DueMotors::cut_from_interrupt() {
  enable_line_low();
  cut_ = true;
}

void DueMotors::on_refresh_tick() {
  if (!enabled_ || cut_) return;
  if (++ticks_since_refresh_ >= kRefreshTimeoutTicks) {
    cut_from_interrupt();
    refresh_timeouts_ = refresh_timeouts_ + 1u;
  }
}

// --- serial -------------------------------------------------------------------

size_t DueSerialLink::read(uint8_t* out, size_t capacity) {
  size_t n = 0;
  while (n < capacity && SerialUSB.available() > 0) {
    const int c = SerialUSB.read();
    if (c < 0) break;
    out[n++] = static_cast<uint8_t>(c);
  }
  return n;
}

size_t DueSerialLink::write(const uint8_t* data, size_t length) {
  // SerialUSB.write() waits for the endpoint bank to drain when given more
  // than fits (a host that opened the port and stopped reading would stall
  // the PD loop). So: the whole frame if it fits the free space now, else
  // nothing; the core counts the frame in tx_dropped (a partial frame would
  // only be garbage for the host to resync past), the port here too.
  const int room = SerialUSB.availableForWrite();
  if (length == 0) return 0;
  if (room <= 0 || static_cast<size_t>(room) < length) {
    ++dropped_writes_;
    return 0;
  }
  const size_t written = SerialUSB.write(data, length);
  if (written != length) ++dropped_writes_;
  return written;
}

// --- watchdog -----------------------------------------------------------------

void DueWatchdog::kick() { WDT_Restart(WDT); }

}  // namespace rehap::due

// Interrupt vectors of the two decoder blocks (names from the SAM3X CMSIS).
extern "C" void TC0_Handler() { rehap::due::encoders.on_interrupt(rehap::hal::Link::kFemur); }
extern "C" void TC6_Handler() { rehap::due::encoders.on_interrupt(rehap::hal::Link::kTibia); }
// The motor refresh timer (TC1 channel 0).
extern "C" void TC3_Handler() {
  (void)TC1->TC_CHANNEL[0].TC_SR;  // acknowledge
  rehap::due::motors.on_refresh_tick();
}
