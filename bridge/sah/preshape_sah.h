/*
 * preshape_sah.h: preshape's C ABI to the SCHUNK Anthropomorphic Hand (SAH).
 *
 * The vendor's driver (class CSAHandCtrlApi, header SAHandCtrlApi.h) is C++ and binary-only. We
 * own this header; two libraries implement it:
 *   - shim.cpp, compiled against the vendor's header and library (crate preshape-sah-shim, when
 *     SAH_SDK_DIR is set): each function is one vendor call;
 *   - the emulator (crate preshape-sah-emulator, a cdylib): one card with two ports, in software.
 * The bridge's `sah` backend loads either at run time ([bridge.sah] library), so one binary runs
 * against both.
 *
 * Conventions. Every call but psah_abi_version, psah_open and psah_close returns an int16_t: 0 or
 * positive on success, negative on an error (the vendor's own code passed through, or one of
 * PSAH_E_* below). Ports are 1 and 2; fingers 0 thumb, 1 first (index), 2 middle, 3 ring.
 * Angles, speeds, torques and forces are the vendor's units, unconverted (the backend's settings
 * say which they are: degrees are likely, and the order of a finger's three angles is an open
 * question of the vendor's documentation; see ../shared/reference/sah-hand.md).
 */
#ifndef PRESHAPE_SAH_H
#define PRESHAPE_SAH_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Version of this ABI; the backend refuses a library that reports another. */
#define PSAH_ABI_VERSION 1u

#define PSAH_FINGERS 4
#define PSAH_ANGLES 3
/* Temperatures of psah_get_temperatures: 4 fingertips, 4 fingers, the palm. */
#define PSAH_TEMPERATURES 9

/* Controller modes (the vendor's CONTROLLER_*). */
#define PSAH_CONTROLLER_RESET 0
#define PSAH_CONTROLLER_DIRECT 1
#define PSAH_CONTROLLER_POSITION 2
#define PSAH_CONTROLLER_IMPEDANCE 3

/* Errors of our own (vendor codes are passed through as they come). */
#define PSAH_E_NULL (-1000)      /* a null card or output pointer */
#define PSAH_E_ARGUMENT (-1001)  /* a port, finger or mode out of range */
#define PSAH_E_EXCEPTION (-1002) /* the vendor library threw a C++ exception */
#define PSAH_E_NOT_INIT (-1003)  /* a call before psah_init */

typedef struct psah_card psah_card;

/* PSAH_ABI_VERSION of the library. */
uint32_t psah_abi_version(void);

/* Opens the card. `settings` is a TOML document the emulator reads its settings from (the shim
 * ignores it; may be NULL). On failure returns NULL with a message in `error` (NUL-terminated,
 * at most error_len bytes). */
psah_card *psah_open(const char *settings, char *error, size_t error_len);
/* Closes the card (NULL is ignored). */
void psah_close(psah_card *card);

/* SAHandInit. */
int16_t psah_init(psah_card *card);
/* GetBoardInfo, as text (NUL-terminated, at most len bytes). */
int16_t psah_board_info(psah_card *card, char *info, size_t len);
/* GetCounter: the card's cycle counter for the port; a counter that stops means frozen data. */
int16_t psah_get_counter(psah_card *card, int32_t port, uint32_t *counter);

/* SetFingerEnable / GetFingerEnableState. */
int16_t psah_set_finger_enable(psah_card *card, int32_t port, int32_t finger, int32_t enable);
int16_t psah_get_finger_enable(psah_card *card, int32_t port, int32_t finger, int32_t *enable);
/* SetController / GetController (PSAH_CONTROLLER_*). */
int16_t psah_set_controller(psah_card *card, int32_t port, int32_t mode);
int16_t psah_get_controller(psah_card *card, int32_t port, int32_t *mode);
/* SetEmergencyStop / GetEmergencyStop (1 stopped, 0 running). */
int16_t psah_set_emergency_stop(psah_card *card, int32_t port, int32_t stop);
int16_t psah_get_emergency_stop(psah_card *card, int32_t port, int32_t *stop);

/* SetThumbAngle / GetThumbAngle (the thumb base's rotation in the palm), SetThumbBrake (1 brake,
 * 0 run). */
int16_t psah_set_thumb_angle(psah_card *card, int32_t port, int32_t angle);
int16_t psah_get_thumb_angle(psah_card *card, int32_t port, int32_t *angle);
int16_t psah_set_thumb_brake(psah_card *card, int32_t port, int32_t brake);

/* MoveFinger: one finger's three angles, each at most at its speed. */
int16_t psah_move_finger(psah_card *card, int32_t port, int32_t finger, const float angle[PSAH_ANGLES],
                         const float speed[PSAH_ANGLES]);
/* MoveHand: all four fingers at once, finger-major (12 values each). */
int16_t psah_move_hand(psah_card *card, int32_t port, const float angle[PSAH_FINGERS * PSAH_ANGLES],
                       const float speed[PSAH_FINGERS * PSAH_ANGLES]);
/* SetVelocityLimits / SetPositionLimits of one finger. */
int16_t psah_set_velocity_limits(psah_card *card, int32_t port, int32_t finger, const float max[PSAH_ANGLES]);
int16_t psah_set_position_limits(psah_card *card, int32_t port, int32_t finger, const float min[PSAH_ANGLES],
                                 const float max[PSAH_ANGLES]);

/* GetJointAngle / GetJointSpeed / GetJointTorque of one finger. */
int16_t psah_get_joint_angle(psah_card *card, int32_t port, int32_t finger, float angle[PSAH_ANGLES]);
int16_t psah_get_joint_speed(psah_card *card, int32_t port, int32_t finger, float speed[PSAH_ANGLES]);
int16_t psah_get_joint_torque(psah_card *card, int32_t port, int32_t finger, float torque[PSAH_ANGLES]);
/* GetFingerTipFT: force (x, y, z) then torque (x, y, z) in the fingertip's frame. */
int16_t psah_get_finger_tip_ft(psah_card *card, int32_t port, int32_t finger, float ft[6]);
/* GetTipTemp x4, GetFingerTemp x4, GetPalmTemp. */
int16_t psah_get_temperatures(psah_card *card, int32_t port, float temperature[PSAH_TEMPERATURES]);

#ifdef __cplusplus
}
#endif

#endif /* PRESHAPE_SAH_H */
