/*
 * STAND-IN for the vendor's SAHandCtrlApi.h. NOT the vendor's file.
 *
 * Written by the preshape project from the public description of the API in
 * ../shared/reference/sah-hand.md (call names, "all calls return short", constants) and from how
 * published drivers call it, so that CI compiles shim.cpp while the SDK is absent and the shim
 * cannot rot. Every signature here is our reading, not the vendor's declaration: where the real
 * header differs, the real header wins, and shim.cpp is what to adapt (build with SAH_SDK_DIR set
 * to the SDK, see README "The SAH hand"). There is no implementation behind this header.
 */
#ifndef PRESHAPE_STAND_IN_SAHANDCTRLAPI_H
#define PRESHAPE_STAND_IN_SAHANDCTRLAPI_H

#ifndef TRUE
#define TRUE 1
#endif
#ifndef FALSE
#define FALSE 0
#endif

#define PORT_1 1
#define PORT_2 2

#define THUMB 0
#define FIRST_FINGER 1
#define MIDDLE_FINGER 2
#define RING_FINGER 3

#define CONTROLLER_RESET 0
#define CONTROLLER_DIRECT 1
#define CONTROLLER_POSITION 2
#define CONTROLLER_IMPEDANCE 3

#define BRAKE 1
#define RUN 0

#define HAND_CONFIG_RIGHT 0
#define HAND_CONFIG_LEFT 1

class CSAHandCtrlApi {
public:
    CSAHandCtrlApi();
    virtual ~CSAHandCtrlApi();

    short SAHandInit();
    short GetBoardInfo(char *info);
    short ResetDSP();
    short GetCounter(int port, int *counter);

    short SetFingerEnable(int port, int finger, int enable);
    short GetFingerEnableState(int port, int finger, int *enable);
    short SetEmergencyStop(int port, int state);
    short GetEmergencyStop(int port, int *state);

    short SetController(int port, int mode);
    short GetController(int port, int *mode);

    short SetThumbAngle(int port, int angle);
    short GetThumbAngle(int port, int *angle);
    short SetThumbBrake(int port, int state);
    short GetThumbBrake(int port, int *state);

    short MoveFinger(int port, int finger, float *angle, float *velocity, int interval = 0);
    short MoveHand(int port, float *angle, float *velocity, int interval = 0);
    short SetDirectControlPWM(int port, int finger, float *pwm);

    short SetStiffnessFactor(int port, int finger, float *factor);
    short SetVelocityLimits(int port, int finger, float *max);
    short SetPositionLimits(int port, int finger, float *min, float *max);
    short ResetPositionLimits(int port);
    short GetFingerLimitsStatus(int port, int finger, int *status);

    short GetJointAngle(int port, int finger, float *angle);
    short GetJointSpeed(int port, int finger, float *speed);
    short GetJointTorque(int port, int finger, float *torque);
    short GetCommandedValues(int port, int finger, float *angle, float *velocity);
    short GetHandConfig(int port, int *config);

    short ClearTorqueSensorOffset(int port, int finger);
    short GetFingerTipFT(int port, int finger, float *ft);
    short GetTipTemp(int port, int finger, float *temperature);
    short GetFingerTemp(int port, int finger, float *temperature);
    short GetPalmTemp(int port, float *temperature);
};

#endif /* PRESHAPE_STAND_IN_SAHANDCTRLAPI_H */
