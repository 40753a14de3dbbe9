// shim.cpp: preshape_sah.h over the vendor's CSAHandCtrlApi. One C function per vendor call; no
// policy here (the bridge's `sah` backend decides what to call when). A C++ exception never
// crosses the C ABI: it becomes PSAH_E_EXCEPTION.
//
// Built by crate preshape-sah-shim: as a shared library against the SDK when SAH_SDK_DIR is set,
// and otherwise compiled (not linked) against stand-in/SAHandCtrlApi.h so that it keeps building.

#include "preshape_sah.h"

#include <SAHandCtrlApi.h>

#include <cstdio>
#include <cstring>
#include <new>

struct psah_card {
    CSAHandCtrlApi api;
    bool initialised = false;
};

namespace {

bool port_ok(int32_t port) { return port == PORT_1 || port == PORT_2; }
bool finger_ok(int32_t finger) { return finger >= 0 && finger < PSAH_FINGERS; }

// Runs one vendor call: checks the card (and that psah_init ran, unless `needs_init` is false),
// turns exceptions into PSAH_E_EXCEPTION.
template <typename F>
int16_t call(psah_card *card, bool needs_init, F f) {
    if (card == nullptr) return PSAH_E_NULL;
    if (needs_init && !card->initialised) return PSAH_E_NOT_INIT;
    try {
        return static_cast<int16_t>(f(card->api));
    } catch (...) {
        return PSAH_E_EXCEPTION;
    }
}

template <typename F>
int16_t on_port(psah_card *card, int32_t port, F f) {
    if (!port_ok(port)) return PSAH_E_ARGUMENT;
    return call(card, true, f);
}

template <typename F>
int16_t on_finger(psah_card *card, int32_t port, int32_t finger, F f) {
    if (!finger_ok(finger)) return PSAH_E_ARGUMENT;
    return on_port(card, port, f);
}

// A getter of one integer: `get` has the vendor write it into an int, which goes out as `T` (the
// vendor's call runs through `on_port` or `on_finger`, passed as `run`).
template <typename T, typename Run, typename Get>
int16_t get_int(T *out, Run run, Get get) {
    if (out == nullptr) return PSAH_E_NULL;
    int value = 0;
    int16_t r = run([&](CSAHandCtrlApi &a) { return get(a, &value); });
    *out = static_cast<T>(value);
    return r;
}

}  // namespace

extern "C" {

uint32_t psah_abi_version(void) { return PSAH_ABI_VERSION; }

psah_card *psah_open(const char *, char *error, size_t error_len) {
    try {
        return new psah_card();
    } catch (...) {
        if (error != nullptr && error_len > 0) std::snprintf(error, error_len, "CSAHandCtrlApi's constructor threw");
        return nullptr;
    }
}

void psah_close(psah_card *card) { delete card; }

int16_t psah_init(psah_card *card) {
    int16_t r = call(card, false, [](CSAHandCtrlApi &a) { return a.SAHandInit(); });
    if (r >= 0) card->initialised = true;
    return r;
}

int16_t psah_board_info(psah_card *card, char *info, size_t len) {
    if (info == nullptr || len == 0) return PSAH_E_NULL;
    // The vendor's GetBoardInfo writes into a buffer of its own choosing: give it a large one.
    char buffer[1024] = {0};
    int16_t r = call(card, true, [&](CSAHandCtrlApi &a) { return a.GetBoardInfo(buffer); });
    if (r >= 0) std::snprintf(info, len, "%s", buffer);
    return r;
}

int16_t psah_get_counter(psah_card *card, int32_t port, uint32_t *counter) {
    return get_int(counter, [&](auto f) { return on_port(card, port, f); },
                   [&](CSAHandCtrlApi &a, int *v) { return a.GetCounter(port, v); });
}

int16_t psah_set_finger_enable(psah_card *card, int32_t port, int32_t finger, int32_t enable) {
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.SetFingerEnable(port, finger, enable ? TRUE : FALSE); });
}

int16_t psah_get_finger_enable(psah_card *card, int32_t port, int32_t finger, int32_t *enable) {
    return get_int(enable, [&](auto f) { return on_finger(card, port, finger, f); },
                   [&](CSAHandCtrlApi &a, int *v) { return a.GetFingerEnableState(port, finger, v); });
}

int16_t psah_set_controller(psah_card *card, int32_t port, int32_t mode) {
    if (mode < PSAH_CONTROLLER_RESET || mode > PSAH_CONTROLLER_IMPEDANCE) return PSAH_E_ARGUMENT;
    return on_port(card, port, [&](CSAHandCtrlApi &a) { return a.SetController(port, mode); });
}

int16_t psah_get_controller(psah_card *card, int32_t port, int32_t *mode) {
    return get_int(mode, [&](auto f) { return on_port(card, port, f); },
                   [&](CSAHandCtrlApi &a, int *v) { return a.GetController(port, v); });
}

int16_t psah_set_emergency_stop(psah_card *card, int32_t port, int32_t stop) {
    return on_port(card, port, [&](CSAHandCtrlApi &a) { return a.SetEmergencyStop(port, stop ? TRUE : FALSE); });
}

int16_t psah_get_emergency_stop(psah_card *card, int32_t port, int32_t *stop) {
    return get_int(stop, [&](auto f) { return on_port(card, port, f); },
                   [&](CSAHandCtrlApi &a, int *v) { return a.GetEmergencyStop(port, v); });
}

int16_t psah_set_thumb_angle(psah_card *card, int32_t port, int32_t angle) {
    return on_port(card, port, [&](CSAHandCtrlApi &a) { return a.SetThumbAngle(port, angle); });
}

int16_t psah_get_thumb_angle(psah_card *card, int32_t port, int32_t *angle) {
    return get_int(angle, [&](auto f) { return on_port(card, port, f); },
                   [&](CSAHandCtrlApi &a, int *v) { return a.GetThumbAngle(port, v); });
}

int16_t psah_set_thumb_brake(psah_card *card, int32_t port, int32_t brake) {
    return on_port(card, port, [&](CSAHandCtrlApi &a) { return a.SetThumbBrake(port, brake ? BRAKE : RUN); });
}

int16_t psah_move_finger(psah_card *card, int32_t port, int32_t finger, const float angle[PSAH_ANGLES],
                         const float speed[PSAH_ANGLES]) {
    if (angle == nullptr || speed == nullptr) return PSAH_E_NULL;
    float a3[PSAH_ANGLES], s3[PSAH_ANGLES];
    std::memcpy(a3, angle, sizeof a3);
    std::memcpy(s3, speed, sizeof s3);
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.MoveFinger(port, finger, a3, s3); });
}

int16_t psah_move_hand(psah_card *card, int32_t port, const float angle[PSAH_FINGERS * PSAH_ANGLES],
                       const float speed[PSAH_FINGERS * PSAH_ANGLES]) {
    if (angle == nullptr || speed == nullptr) return PSAH_E_NULL;
    float a12[PSAH_FINGERS * PSAH_ANGLES], s12[PSAH_FINGERS * PSAH_ANGLES];
    std::memcpy(a12, angle, sizeof a12);
    std::memcpy(s12, speed, sizeof s12);
    return on_port(card, port, [&](CSAHandCtrlApi &a) { return a.MoveHand(port, a12, s12); });
}

int16_t psah_set_velocity_limits(psah_card *card, int32_t port, int32_t finger, const float max[PSAH_ANGLES]) {
    if (max == nullptr) return PSAH_E_NULL;
    float m3[PSAH_ANGLES];
    std::memcpy(m3, max, sizeof m3);
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.SetVelocityLimits(port, finger, m3); });
}

int16_t psah_set_position_limits(psah_card *card, int32_t port, int32_t finger, const float min[PSAH_ANGLES],
                                 const float max[PSAH_ANGLES]) {
    if (min == nullptr || max == nullptr) return PSAH_E_NULL;
    float lo[PSAH_ANGLES], hi[PSAH_ANGLES];
    std::memcpy(lo, min, sizeof lo);
    std::memcpy(hi, max, sizeof hi);
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.SetPositionLimits(port, finger, lo, hi); });
}

int16_t psah_get_joint_angle(psah_card *card, int32_t port, int32_t finger, float angle[PSAH_ANGLES]) {
    if (angle == nullptr) return PSAH_E_NULL;
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.GetJointAngle(port, finger, angle); });
}

int16_t psah_get_joint_speed(psah_card *card, int32_t port, int32_t finger, float speed[PSAH_ANGLES]) {
    if (speed == nullptr) return PSAH_E_NULL;
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.GetJointSpeed(port, finger, speed); });
}

int16_t psah_get_joint_torque(psah_card *card, int32_t port, int32_t finger, float torque[PSAH_ANGLES]) {
    if (torque == nullptr) return PSAH_E_NULL;
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.GetJointTorque(port, finger, torque); });
}

int16_t psah_get_finger_tip_ft(psah_card *card, int32_t port, int32_t finger, float ft[6]) {
    if (ft == nullptr) return PSAH_E_NULL;
    return on_finger(card, port, finger, [&](CSAHandCtrlApi &a) { return a.GetFingerTipFT(port, finger, ft); });
}

int16_t psah_get_temperatures(psah_card *card, int32_t port, float temperature[PSAH_TEMPERATURES]) {
    if (temperature == nullptr) return PSAH_E_NULL;
    return on_port(card, port, [&](CSAHandCtrlApi &a) {
        for (int f = 0; f < PSAH_FINGERS; ++f) {
            short r = a.GetTipTemp(port, f, &temperature[f]);
            if (r < 0) return r;
            r = a.GetFingerTemp(port, f, &temperature[PSAH_FINGERS + f]);
            if (r < 0) return r;
        }
        return a.GetPalmTemp(port, &temperature[2 * PSAH_FINGERS]);
    });
}

}  // extern "C"
