// Sine and cosine of an angle in degrees, in float, without libm.
//
// newlib's sinf/cosf are correct but big and slow on a Cortex-M3 without
// FPU; the gravity feed-forward needs two cosines per period to ~1e-6, not
// to the last ulp. Range reduction is exact in degrees (multiples of 90),
// then a short Taylor polynomial on [-45, 45] deg: |error| < 4e-7.
#pragma once

namespace rehap::control {

float sin_deg(float angle_deg);
float cos_deg(float angle_deg);

}  // namespace rehap::control
