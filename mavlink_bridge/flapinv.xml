<?xml version="1.0"?>
<!-- flapinv MAVLink 2 dialect: wing kinematics commands, body wrench setpoints and bridge status
     of a flapping-wing MAV whose inverse model sits between the autopilot and the wing drivers.
     Message ids 60500-60509: outside every range allocated or pending in MAVLink's all.xml
     (storm32 60000-60049, AVSSUAS 60050-60099, reserved 53000-53999, next 52610-60000). -->
<mavlink>
  <include>common.xml</include>
  <dialect>250</dialect>
  <enums>
    <enum name="FLAPINV_BRIDGE_STATE">
      <description>State of the flapinv bridge.</description>
      <entry value="0" name="FLAPINV_BRIDGE_STATE_WAITING">
        <description>No autopilot heartbeat or setpoint seen yet; no wing command sent.</description>
      </entry>
      <entry value="1" name="FLAPINV_BRIDGE_STATE_ACTIVE">
        <description>Setpoints arrive; wing commands come from the controller chain.</description>
      </entry>
      <entry value="2" name="FLAPINV_BRIDGE_STATE_FAILSAFE">
        <description>Heartbeat or setpoints lost longer than the timeout: bounded failsafe wing command.</description>
      </entry>
    </enum>
    <enum name="FLAPINV_WING_FLAGS" bitmask="true">
      <description>Conditions of one wing command.</description>
      <entry value="1" name="FLAPINV_WING_FLAGS_POLICY_FALLBACK">
        <description>The inverse model gave a non-finite prediction; the lookup table's command was sent.</description>
      </entry>
      <entry value="2" name="FLAPINV_WING_FLAGS_CLIPPED">
        <description>The command was clipped to the training envelope.</description>
      </entry>
      <entry value="4" name="FLAPINV_WING_FLAGS_FAILSAFE">
        <description>Failsafe command (link lost).</description>
      </entry>
      <entry value="8" name="FLAPINV_WING_FLAGS_ALLOCATION_FALLBACK">
        <description>The allocation QP failed its checks; the clipped pseudo-inverse was used.</description>
      </entry>
      <entry value="16" name="FLAPINV_WING_FLAGS_SATURATED">
        <description>The wing's lift target is at its envelope bound.</description>
      </entry>
      <entry value="32" name="FLAPINV_WING_FLAGS_NO_PREDICTION">
        <description>The policy predicts no angles (baseline or failsafe); elevation and pitch are zero.</description>
      </entry>
    </enum>
    <enum name="FLAPINV_WRENCH_FLAGS" bitmask="true">
      <description>Conditions of a wrench setpoint.</description>
      <entry value="1" name="FLAPINV_WRENCH_FLAGS_HOLD">
        <description>Vehicle held on its stand (spin-up): integrators frozen.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="60500" name="FLAPINV_WING_KINEMATICS">
      <description>Kinematics command of one wing for one wingbeat: the stroke drive (Berman-Wang amplitude, shape, offset) and the angles expected at two wingbeat phases.</description>
      <field type="uint64_t" name="time_usec" units="us">Bridge time the command was made (autopilot boot time base).</field>
      <field type="uint64_t" name="beat_start_usec" units="us">Start of the wingbeat the command applies to (autopilot boot time).</field>
      <field type="uint32_t" name="setpoint_time_ms" units="ms">time_boot_ms of the setpoint this command answers (0 for failsafe commands).</field>
      <field type="uint32_t" name="seq">Command counter of the bridge (one per control step).</field>
      <field type="uint8_t" name="wing_id">Wing index (0 = first wing of the vehicle preset).</field>
      <field type="uint8_t" name="flags" enum="FLAPINV_WING_FLAGS" display="bitmask">Conditions of this command.</field>
      <field type="float" name="frequency" units="Hz">Flapping frequency.</field>
      <field type="float" name="stroke_amplitude" units="rad">Peak-to-peak stroke amplitude.</field>
      <field type="float" name="stroke_shape">Berman-Wang shape parameter K (0 sine, 1 triangle).</field>
      <field type="float" name="stroke_offset" units="rad">Stroke offset (mean stroke angle).</field>
      <field type="float" name="lift_target" units="N">Allocated wingbeat-mean lift of this wing.</field>
      <field type="float[2]" name="phase">Wingbeat phases (0..1) of the angle samples.</field>
      <field type="float[2]" name="stroke" units="rad">Stroke angle phi at the phases.</field>
      <field type="float[2]" name="elevation" units="rad">Elevation angle theta predicted at the phases.</field>
      <field type="float[2]" name="pitch" units="rad">Pitch angle psi predicted at the phases.</field>
    </message>
    <message id="60501" name="FLAPINV_WRENCH_SETPOINT">
      <description>Body wrench setpoint (wingbeat mean, body frame FLU: x forward, y left, z up; torques about the centre of mass).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Autopilot boot time.</field>
      <field type="uint8_t" name="target_system">System id of the bridge.</field>
      <field type="uint8_t" name="target_component">Component id of the bridge.</field>
      <field type="uint8_t" name="flags" enum="FLAPINV_WRENCH_FLAGS" display="bitmask">Conditions of this setpoint.</field>
      <field type="float" name="thrust" units="N">Force along body z.</field>
      <field type="float" name="torque_x" units="N.m">Roll torque about body x.</field>
      <field type="float" name="torque_y" units="N.m">Pitch torque about body y.</field>
      <field type="float" name="torque_z" units="N.m">Yaw torque about body z.</field>
    </message>
    <message id="60502" name="FLAPINV_BRIDGE_STATUS">
      <description>Health of the flapinv bridge.</description>
      <field type="uint64_t" name="time_usec" units="us">Bridge time.</field>
      <field type="uint8_t" name="state" enum="FLAPINV_BRIDGE_STATE">Bridge state.</field>
      <field type="uint16_t" name="failsafe_events">Times the failsafe was entered.</field>
      <field type="uint32_t" name="commands">Control steps run (wing command sets sent).</field>
      <field type="uint32_t" name="setpoints">Setpoints accepted.</field>
      <field type="uint32_t" name="allocation_fallbacks">Allocation QP fallbacks.</field>
      <field type="uint32_t" name="policy_fallbacks">Wing commands from the fallback table.</field>
      <field type="uint32_t" name="bad_frames">Malformed frames and CRC errors received.</field>
      <field type="uint32_t" name="ignored">Messages ignored (other system/component ids, unused types).</field>
      <field type="uint32_t" name="queue_drops">Datagrams dropped by a full receive queue.</field>
      <field type="uint32_t" name="model_id">First 4 bytes of the model's sha256 (big-endian).</field>
      <field type="uint32_t" name="last_step_us" units="us">Compute time of the last control step (0 in lockstep).</field>
      <field type="char[16]" name="model">Model kind and name.</field>
      <extensions/>
      <field type="uint32_t" name="rejected">Well-framed messages rejected for their content (NaN or infinite values, a zero quaternion, values beyond physical limits, a time stamp off the autopilot clock).</field>
    </message>
  </messages>
</mavlink>
