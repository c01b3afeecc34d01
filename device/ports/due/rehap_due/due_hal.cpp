// The Due hardware layer; see due_hal.h.
#include "due_hal.h"

namespace rehap::due {

DueEncoders encoders;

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

}  // namespace

void safe_outputs() {
  // Enable first: with the bridges off nothing else matters.
  pinMode(kBridgeEnablePin, OUTPUT);
  digitalWrite(kBridgeEnablePin, LOW);
  pinMode(kFemurDirectionPin, OUTPUT);
  digitalWrite(kFemurDirectionPin, LOW);
  pinMode(kTibiaDirectionPin, OUTPUT);
  digitalWrite(kTibiaDirectionPin, LOW);
  if (PWM->PWM_SR & ((1u << kFemurPwmChannel) | (1u << kTibiaPwmChannel))) {
    PWMC_SetDutyCycle(PWM, kFemurPwmChannel, 0);
    PWMC_SetDutyCycle(PWM, kTibiaPwmChannel, 0);
  }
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
  if (!enabled_) {
    digitalWrite(kBridgeEnablePin, HIGH);
    enabled_ = true;
  }
}

void DueMotors::disable() {
  digitalWrite(kBridgeEnablePin, LOW);  // the safety path: first and at once
  PWMC_SetDutyCycle(PWM, kFemurPwmChannel, 0);
  PWMC_SetDutyCycle(PWM, kTibiaPwmChannel, 0);
  enabled_ = false;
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
  // SerialUSB drops bytes (returns 0) while no host has the port open, and
  // sends one endpoint bank at a time; report what was accepted.
  const int room = SerialUSB.availableForWrite();
  if (room <= 0) return 0;
  const size_t chunk = length < static_cast<size_t>(room) ? length : static_cast<size_t>(room);
  return SerialUSB.write(data, chunk);
}

// --- watchdog -----------------------------------------------------------------

void DueWatchdog::kick() { WDT_Restart(WDT); }

}  // namespace rehap::due

// Interrupt vectors of the two decoder blocks (names from the SAM3X CMSIS).
extern "C" void TC0_Handler() { rehap::due::encoders.on_interrupt(rehap::hal::Link::kFemur); }
extern "C" void TC6_Handler() { rehap::due::encoders.on_interrupt(rehap::hal::Link::kTibia); }
