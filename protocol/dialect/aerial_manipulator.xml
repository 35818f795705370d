<?xml version="1.0"?>
<!--
  Private MAVLink dialect of the aerial-manipulator SITL.

  Frames on the wire are MAVLink's: local NED for world vectors, FRD for body vectors.
  Message ids 24900-24919 and MAV_CMD ids 39100-39119 collide with no dialect shipped with
  pymavlink 2.4.50 (tests/protocol/test_dialect.py proves it).

  Actuator channel map of HIL_ACTUATOR_CONTROLS on the sim link (contract):
    controls[0..3]  rotor speed commands, normalised 0..1: omega_cmd_i = controls[i] * ROTOR_OMEGA_MAX
                    (ROTOR_OMEGA_MAX = 1100 rad/s, linear in speed as PX4's Gazebo motor model).
                    Rotor order (seen from above): 1 rear-left CW, 2 rear-right CCW, 3 front-right CW,
                    4 front-left CCW (paper-spec section 3). This is NOT ArduPilot's or PX4's motor order.
    controls[4..5]  arm joint 1 and 2 acceleration commands, normalised -1..1:
                    qdd_cmd_j = controls[4+j] * 300 rad/s^2 (the spec's acceleration-level servo, section 4).
                    Positive joint angles rotate the link from straight down toward forward (spec section 4).
    controls[6..15] 0.
  Rotors are commanded to 0 while disarmed. flags bit 0 (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP) is set.
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="AM_CONTACT_STATE">
      <description>State of the contact task state machine.</description>
      <entry value="0" name="AM_CONTACT_STATE_IDLE"><description>No contact task.</description></entry>
      <entry value="1" name="AM_CONTACT_STATE_APPROACH"><description>Moving toward the surface.</description></entry>
      <entry value="2" name="AM_CONTACT_STATE_ENGAGE"><description>In contact, force converging to its target.</description></entry>
      <entry value="3" name="AM_CONTACT_STATE_SLIDE"><description>Holding the force target while sliding along the path.</description></entry>
      <entry value="4" name="AM_CONTACT_STATE_RETRACT"><description>Leaving the surface.</description></entry>
      <entry value="5" name="AM_CONTACT_STATE_DONE"><description>Task finished.</description></entry>
      <entry value="6" name="AM_CONTACT_STATE_FAILED"><description>Task aborted (force limit, lost contact, timeout).</description></entry>
    </enum>
    <enum name="AM_TRAJECTORY_TYPE">
      <description>Trajectory shapes run by the flight stack at 1 kHz.</description>
      <entry value="0" name="AM_TRAJECTORY_SPIRAL"><description>Paper spiral: x = r sin(w t), y = r cos(w t), z climbs at a rate.</description></entry>
      <entry value="1" name="AM_TRAJECTORY_CIRCLE"><description>Horizontal circle at constant altitude.</description></entry>
      <entry value="2" name="AM_TRAJECTORY_LINE"><description>Straight line at constant speed.</description></entry>
      <entry value="3" name="AM_TRAJECTORY_FIGURE_EIGHT"><description>Horizontal figure-eight (lemniscate of Gerono) at constant altitude centred on the start: x = a sin(w t), y = (a/2) sin(2 w t).</description></entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="39100" name="MAV_CMD_AM_SET_FORCE_TARGET" hasLocation="false" isDestination="false">
        <description>Set the end-effector contact-force target (normal force pressed into the surface).</description>
        <param index="1" label="Force" units="N" minValue="0">Normal force target.</param>
        <param index="2">Empty.</param>
        <param index="3">Empty.</param>
        <param index="4">Empty.</param>
        <param index="5">Empty.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="39101" name="MAV_CMD_AM_CONTACT_TASK" hasLocation="false" isDestination="false">
        <description>Contact task: approach the surface below, engage at the force target, slide along a direction for a distance, retract.</description>
        <param index="1" label="Force" units="N" minValue="0">Force target while engaged and sliding.</param>
        <param index="2" label="Slide North" units="m">Slide displacement, north component (local NED).</param>
        <param index="3" label="Slide East" units="m">Slide displacement, east component (local NED).</param>
        <param index="4" label="Speed" units="m/s" minValue="0">Slide speed (0: default AM_SLIDE_SPEED).</param>
        <param index="5" label="Retract" minValue="0" maxValue="1" increment="1">1: retract and climb after the slide; 0: stay in contact.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="39102" name="MAV_CMD_AM_TRAJECTORY" hasLocation="false" isDestination="false">
        <description>Fly a trajectory generated on board at 1 kHz, starting at the current position.</description>
        <param index="1" label="Type" enum="AM_TRAJECTORY_TYPE">Trajectory shape.</param>
        <param index="2" label="Radius/Length" units="m">Spiral or circle radius; line length; figure-eight half width a.</param>
        <param index="3" label="Rate" units="rad/s">Angular rate (spiral, circle, figure-eight); line: speed in m/s.</param>
        <param index="4" label="Climb" units="m/s">Vertical rate (spiral); heading in rad (line, NED yaw); figure-eight: peak acceleration in m/s^2 (0: from the rate).</param>
        <param index="5" label="Duration" units="s" minValue="0">Duration.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="39103" name="MAV_CMD_AM_CONTACT_RETRACT" hasLocation="false" isDestination="false">
        <description>Leave contact now: retract the arm target and climb to the approach height.</description>
        <param index="1">Empty.</param>
        <param index="2">Empty.</param>
        <param index="3">Empty.</param>
        <param index="4">Empty.</param>
        <param index="5">Empty.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="39104" name="MAV_CMD_AM_SET_CONTACT_PLANE" hasLocation="false" isDestination="false">
        <description>Set the contact plane of the next contact tasks (a plane of any pose: floor, wall, ceiling, incline): the task approaches along its normal, turns so that the arm's plane contains the normal, pushes into it. Refused (with the reason) if the arm cannot push along the normal. Param4 = 1 clears it: contact tasks approach the surface below again. In a mission item (MISSION_ITEM_INT, frame MAV_FRAME_LOCAL_NED) x, y are the point's north, east in m * 1e4.</description>
        <param index="1" label="Normal North">Outward normal of the plane (towards the vehicle), north component (local NED; normalised on board).</param>
        <param index="2" label="Normal East">Outward normal, east component.</param>
        <param index="3" label="Normal Down">Outward normal, down component (-1 for a floor, +1 for a ceiling).</param>
        <param index="4" label="Clear" minValue="0" maxValue="1" increment="1">0: set the plane; 1: clear it (the other params are ignored).</param>
        <param index="5" label="Point North" units="m">A point on the plane where the tip touches it, north (local NED).</param>
        <param index="6" label="Point East" units="m">The point, east (local NED).</param>
        <param index="7" label="Point Down" units="m">The point, down (local NED).</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="24900" name="JOINT_STATE">
      <description>Arm joint state from the simulator (sim link, every step).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float[2]" name="position" units="rad">Joint angles q1, q2 (0,0 hangs straight down; positive toward forward).</field>
      <field type="float[2]" name="velocity" units="rad/s">Joint rates.</field>
      <field type="float[2]" name="torque" units="Nm">Joint torques the servo needs (Newton-Euler inward recursion).</field>
    </message>
    <message id="24901" name="CONTACT_WRENCH">
      <description>End-effector force sensor (sim link, every step): force the environment exerts on the tip.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float[3]" name="force_ned" units="N">Environment force on the tip, local NED.</field>
      <field type="float" name="normal_force" units="N">Measured normal force (along the surface normal, positive pressing).</field>
      <field type="uint8_t" name="in_contact">1 while the tip penetrates the surface.</field>
    </message>
    <message id="24902" name="FORCE_TARGET">
      <description>Contact-force target setpoint (an offboard stream or the vehicle's report of its target).</description>
      <field type="uint64_t" name="time_usec" units="us">Time.</field>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="float" name="force" units="N">Normal force target.</field>
    </message>
    <message id="24903" name="CONTACT_STATUS">
      <description>Contact controller status (GCS link).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float" name="force_target" units="N">Normal force target.</field>
      <field type="float" name="force_measured" units="N">Measured normal force.</field>
      <field type="float" name="admittance_offset" units="m">Admittance offset of the tip target along the arm's down axis.</field>
      <field type="float[2]" name="joint_target" units="rad">Joint angle targets from inverse kinematics.</field>
      <field type="uint8_t" name="state" enum="AM_CONTACT_STATE">Contact task state.</field>
      <field type="uint8_t" name="in_contact">1 while force is measured.</field>
    </message>
    <message id="24904" name="CONTROLLER_STATUS">
      <description>NTSM+DOB controller internals, every control tick (sim link) and at a stream rate (GCS link).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time of the tick.</field>
      <field type="float[3]" name="pos_ref" units="m">Position reference, local NED.</field>
      <field type="float[3]" name="vel_ref" units="m/s">Velocity reference, local NED.</field>
      <field type="float[3]" name="att_ref" units="rad">Attitude reference after the command filter (roll, pitch, yaw, NED Euler).</field>
      <field type="float[6]" name="sliding" units="">Sliding surfaces x, y, z (NED, m) and roll, pitch, yaw (rad).</field>
      <field type="float[3]" name="dob_force" units="N">Disturbance-observer force estimate, local NED.</field>
      <field type="float[3]" name="dob_torque" units="Nm">Disturbance-observer torque estimate, roll, pitch, yaw axes (FRD).</field>
      <field type="float[4]" name="wrench" units="">Applied thrust (N) and torques (Nm, FRD) after mixer saturation.</field>
      <field type="uint8_t" name="saturated">Bit i set while rotor i+1 is clipped at a speed limit.</field>
      <field type="uint8_t" name="dob_enabled">Bit i set while the observer of axis i (x,y,z,roll,pitch,yaw) is on.</field>
    </message>
    <message id="24905" name="DISTURBANCE_TRUTH">
      <description>What the simulator knows about the disturbances (sim link), to compare with the observer estimates.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float[3]" name="lumped_force" units="N">Lumped force disturbance of the controller's design model (spec section 2), local NED.</field>
      <field type="float[3]" name="lumped_torque" units="Nm">Lumped torque disturbance of the design model, roll, pitch, yaw axes (FRD).</field>
      <field type="float[3]" name="ext_force" units="N">Configured external force (constant, gusts, wind), local NED.</field>
      <field type="float[3]" name="ext_torque" units="Nm">Configured external torque, FRD.</field>
      <field type="float[3]" name="arm_force" units="N">Arm reaction force on the body, local NED.</field>
    </message>
    <message id="24906" name="GROUND_TRUTH">
      <description>The simulator's exact state (sim link, every step), for logs, analysis and tests only: the flight stack never reads it. Kept in sim.tlog with the sensors' measurements, so that an estimate can be judged against it.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float[3]" name="position" units="m">Position, local NED.</field>
      <field type="float[3]" name="velocity" units="m/s">Velocity, local NED.</field>
      <field type="float[4]" name="q">Attitude quaternion (w, x, y, z), NED to FRD.</field>
      <field type="float[3]" name="rates" units="rad/s">Body rates, FRD.</field>
      <field type="float[2]" name="joint_position" units="rad">Joint angles q1, q2.</field>
      <field type="float[2]" name="joint_velocity" units="rad/s">Joint rates.</field>
      <field type="float[3]" name="tip_force" units="N">Environment force on the tip, local NED.</field>
      <field type="float[3]" name="gyro_bias" units="rad/s">The gyro's true bias (turn-on, random walk and instability), FRD; 0 without a sensor model.</field>
      <field type="float[3]" name="accel_bias" units="m/s/s">The accelerometer's true bias, FRD; 0 without a sensor model.</field>
      <field type="float" name="baro_bias" units="m">The barometer's true error as pressure altitude (offset and drift), positive reading high; 0 without a sensor model.</field>
      <field type="uint8_t" name="in_contact">1 while the tip penetrates the contact surface.</field>
    </message>
  </messages>
</mavlink>
