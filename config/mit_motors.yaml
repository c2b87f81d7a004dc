# MIT-mode encoding ranges of CAN drives (qddleg_core.devices.mit_protocol.MitRanges).
# These are firmware constants: the command/reply fields are 16/12-bit integers spread over
# [min, max]; values outside are clamped (commands) or wrap/saturate (replies). Units are at
# the motor module's output shaft (after an AK module's internal gear, before any external
# gearbox such as the thesis's 23.36:1).
#
# Sources:
#  [CM]  CubeMars AK series driver manual, MIT-mode parameter table (P/V/T/Kp/Kd ranges,
#        8-byte reply with temperature byte over -40..215 degC and error code).
#  [TCC] github.com/neurobionics/TMotorCANControl, src/TMotorCANControl/mit_can.py,
#        dict MIT_Params (AK80-9, AK10-9, AK60-6, AK70-10, AK80-6, AK80-64), "thresholds are in
#        the datasheet for the motor on cubemars.com".
#  [BK]  Ben Katz mini-cheetah motor controller firmware defaults (P +-12.5 rad, V +-65 rad/s,
#        Kp 0..500, Kd 0..5, T +-18 N m), mirrored in github.com/threevc/
#        TMotor-Motor-Control-via-ROS (motor_functions.ino, float_to_uint by Ben Katz).
#  [CM108] CubeMars "AK Series Actuator Driver Manual V1.0.8", MIT power mode, p. 50: the
#        range table for AK10-9, AK60-6, AK70-10, AK80-6, AK80-9, AK80-64 (the last printed
#        "AK80-80" in the text we read; its T +-144 is the AK80-64's) (V +-50, +-45,
#        +-50, +-76, +-50, +-8 rad/s; T +-65, +-15, +-25, +-12, +-18, +-144 N m; Kp 0..500,
#        Kd 0..5). Note its AK60-6 V +-45 against [TCC]'s +-50 (the AK60-6 preset keeps +-50).
#  [IHMC] IHMC tMotorCore TMotorAK809Parameters: AK80-9 velocity "25.64 according to data
#        sheet" (it uses +-41.87 itself).
#
# Firmware versions. The ranges are compiled into the drive's firmware and differ between
# firmware releases of the same model (AK80-9 V +-50 or +-25.64 rad/s; AK70-10 T +-25 or
# +-24 N m, issue 14), and a host using other ranges than the drive reads every field
# wrongly (a velocity +-50 table on a +-25.64 drive doubles every velocity). Such presets are
# therefore named MODEL@FIRMWARE, FIRMWARE being the firmware table the ranges come from:
#   fw-manual-1.0.8  the table of [CM108] (and [TCC]): the firmware that manual documents;
#   fw-alt-*         the other table reported for the model; which firmware release uses it
#                    is not established from these sources (the field `firmware` says what is
#                    known). Verify on the drive before using one (below).
# The drive's MIT protocol has no frame that reports its firmware version: read it with the
# vendor's tool (CubeMars R-Link adapter + CubeMars upper-computer software, which shows the
# drive's firmware version), or from the vendor by serial number. Then check the ranges: with
# the drive in motor mode and held still, command velocity 0 with kd > 0 and a small known
# feed-forward torque, and compare the torque the reply reports; or spin it at a known speed
# (servo mode / vendor tool) and compare the reply velocity with both tables.
#
# The plain model names AK80-9 and AK70-10 are documented aliases of their @fw-manual-1.0.8
# preset (the ranges these names always had), kept for existing configurations.
#
# Older AK firmware used different ranges for some models (e.g. AK80-9 P +-95.5 rad,
# V +-30 rad/s in github.com/logeexpluoqi/BionicRobotFish Hardware/TMotor/ak80_9.h; AK10-9
# T +-54 N m in github.com/LegoYoda112/slider_joint_control): check your drive's firmware.
aliases:
  AK80-9: AK80-9@fw-manual-1.0.8
  AK70-10: AK70-10@fw-manual-1.0.8
mit_motors:
  AK80-9@fw-manual-1.0.8:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -50.0
    velocity_max_rad_s: 50.0
    torque_min_nm: -18.0
    torque_max_nm: 18.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    firmware: "the firmware of CubeMars driver manual V1.0.8"
    source: "[CM108] p. 50, [TCC] MIT_Params['AK80-9']"
  AK80-9@fw-alt-25.64:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -25.64
    velocity_max_rad_s: 25.64
    torque_min_nm: -18.0
    torque_max_nm: 18.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    firmware: "another AK80-9 firmware release (issue 14); which one is not established"
    source: "issue 14; [IHMC] 'V +-25.64 according to data sheet'; P, T, Kp, Kd as [CM108]"
  AK70-10@fw-manual-1.0.8:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -50.0
    velocity_max_rad_s: 50.0
    torque_min_nm: -25.0
    torque_max_nm: 25.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    firmware: "the firmware of CubeMars driver manual V1.0.8"
    source: "[CM108] p. 50, [TCC] MIT_Params['AK70-10']"
  AK70-10@fw-alt-24:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -50.0
    velocity_max_rad_s: 50.0
    torque_min_nm: -24.0
    torque_max_nm: 24.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    firmware: "another AK70-10 firmware release (issue 14); which one is not established"
    source: "issue 14 (T +-24 N m); P, V, Kp, Kd as [CM108]"
  AK60-6:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -50.0
    velocity_max_rad_s: 50.0
    torque_min_nm: -15.0
    torque_max_nm: 15.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    source: "[CM] [TCC] MIT_Params['AK60-6']"
  AK10-9:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -50.0
    velocity_max_rad_s: 50.0
    torque_min_nm: -65.0
    torque_max_nm: 65.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    source: "[CM] [TCC] MIT_Params['AK10-9'] (V2 firmware; older firmware +-54 N m)"
  AK80-6:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -76.0
    velocity_max_rad_s: 76.0
    torque_min_nm: -12.0
    torque_max_nm: 12.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    source: "[CM] [TCC] MIT_Params['AK80-6']"
  AK80-64:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -8.0
    velocity_max_rad_s: 8.0
    torque_min_nm: -144.0
    torque_max_nm: 144.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    source: "[CM] [TCC] MIT_Params['AK80-64']"
  mini_cheetah:
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -65.0
    velocity_max_rad_s: 65.0
    torque_min_nm: -18.0
    torque_max_nm: 18.0
    kp_min: 0.0
    kp_max: 500.0
    kd_min: 0.0
    kd_max: 5.0
    temperature_offset_c: 0.0
    source: "[BK] mini-cheetah firmware defaults (classic 6-byte reply)"
  thesis_bldc:
    # The thesis's bare BLDC (config/motors.yaml thesis_knee_bldc: 0.5 N m peak, 1200 rad/s
    # no-load) on a mini-cheetah-firmware drive with ranges compiled for it: the AK ranges
    # (+-50 rad/s) cannot represent the 864 rad/s the rotor turns at 37 rad/s behind the
    # 23.36:1 gearbox. Gains are motor-side (kp_motor = kp_joint / GR^2: 5 N m/rad here is
    # 2728 N m/rad at the joint). Project choice, not a catalogue part.
    position_min_rad: -12.5
    position_max_rad: 12.5
    velocity_min_rad_s: -1200.0
    velocity_max_rad_s: 1200.0
    torque_min_nm: -0.6
    torque_max_nm: 0.6
    kp_min: 0.0
    kp_max: 5.0
    kd_min: 0.0
    kd_max: 0.05
    source: "project choice for the thesis motor (see docs/hardware.md)"
