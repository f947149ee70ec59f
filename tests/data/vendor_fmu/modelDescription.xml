<?xml version="1.0" encoding="UTF-8"?>
<!-- A vendor's arm (tests/vendor_fmu/arm.c), described by hand as a vendor's tool would:
     its own variable names and units, Co-Simulation only, a fixed internal step. -->
<fmiModelDescription fmiVersion="2.0" modelName="VendorArm" guid="{7e0c9d2a-4a55-4c1b-9d7e-a2b2c3d4e5f6}"
  description="Two-link arm with joint servos, viscous joint friction and a tip IMU (test vendor plant)"
  generationTool="Acme ArmBuilder 3.1" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="VendorArm" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
    <Unit name="gn"><BaseUnit m="1" s="-2" factor="9.80665"/></Unit>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="N.m/rad"><BaseUnit kg="1" m="2" s="-2" rad="-1"/></Unit>
    <Unit name="N.m/(rad.s)"><BaseUnit kg="1" m="2" s="-3" rad="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="5" stepSize="1e-4"/>
  <ModelVariables>
    <ScalarVariable name="joint[1].torque" valueReference="0" causality="input" variability="continuous" description="External torque at the shoulder"><Real unit="N.m" start="0"/></ScalarVariable>
    <ScalarVariable name="joint[2].torque" valueReference="1" causality="input" variability="continuous" description="External torque at the elbow"><Real unit="N.m" start="0"/></ScalarVariable>
    <ScalarVariable name="joint[1].angle" valueReference="2" causality="output" variability="continuous" description="Shoulder angle from the horizontal"><Real unit="deg"/></ScalarVariable>
    <ScalarVariable name="joint[2].angle" valueReference="3" causality="output" variability="continuous" description="Elbow angle, relative to the upper arm"><Real unit="deg"/></ScalarVariable>
    <ScalarVariable name="imu.ax" valueReference="4" causality="output" variability="continuous" description="Tip IMU along the forearm (specific force)"><Real unit="gn"/></ScalarVariable>
    <ScalarVariable name="imu.ay" valueReference="5" causality="output" variability="continuous" description="Tip IMU across the forearm, pointing inwards"><Real unit="gn"/></ScalarVariable>
    <ScalarVariable name="tip.x" valueReference="6" causality="output" variability="continuous" description="Tip position, horizontal"><Real unit="mm"/></ScalarVariable>
    <ScalarVariable name="tip.y" valueReference="7" causality="output" variability="continuous" description="Tip position, vertical"><Real unit="mm"/></ScalarVariable>
    <ScalarVariable name="arm.m1" valueReference="8" causality="parameter" variability="fixed"><Real unit="kg" start="1.2"/></ScalarVariable>
    <ScalarVariable name="arm.m2" valueReference="9" causality="parameter" variability="fixed"><Real unit="kg" start="1.6"/></ScalarVariable>
    <ScalarVariable name="arm.l1" valueReference="10" causality="parameter" variability="fixed"><Real unit="m" start="0.9"/></ScalarVariable>
    <ScalarVariable name="arm.l2" valueReference="11" causality="parameter" variability="fixed"><Real unit="m" start="0.55"/></ScalarVariable>
    <ScalarVariable name="arm.b1" valueReference="12" causality="parameter" variability="fixed"><Real unit="N.m.s/rad" start="0.8"/></ScalarVariable>
    <ScalarVariable name="arm.b2" valueReference="13" causality="parameter" variability="fixed"><Real unit="N.m.s/rad" start="0.3"/></ScalarVariable>
    <ScalarVariable name="servo.kp[1]" valueReference="14" causality="parameter" variability="fixed"><Real unit="N.m/rad" start="450"/></ScalarVariable>
    <ScalarVariable name="servo.kp[2]" valueReference="15" causality="parameter" variability="fixed"><Real unit="N.m/rad" start="200"/></ScalarVariable>
    <ScalarVariable name="servo.ki[1]" valueReference="16" causality="parameter" variability="fixed"><Real unit="N.m/(rad.s)" start="1400"/></ScalarVariable>
    <ScalarVariable name="servo.ki[2]" valueReference="17" causality="parameter" variability="fixed"><Real unit="N.m/(rad.s)" start="900"/></ScalarVariable>
    <ScalarVariable name="servo.kd[1]" valueReference="18" causality="parameter" variability="fixed"><Real unit="N.m.s/rad" start="60"/></ScalarVariable>
    <ScalarVariable name="servo.kd[2]" valueReference="19" causality="parameter" variability="fixed"><Real unit="N.m.s/rad" start="6"/></ScalarVariable>
    <ScalarVariable name="servo.ref[1]" valueReference="20" causality="parameter" variability="fixed"><Real unit="deg" start="-35"/></ScalarVariable>
    <ScalarVariable name="servo.ref[2]" valueReference="21" causality="parameter" variability="fixed"><Real unit="deg" start="70"/></ScalarVariable>
    <ScalarVariable name="imu.bias_x" valueReference="22" causality="parameter" variability="fixed"><Real unit="gn" start="0.02"/></ScalarVariable>
    <ScalarVariable name="imu.bias_y" valueReference="23" causality="parameter" variability="fixed"><Real unit="gn" start="-0.01"/></ScalarVariable>
    <ScalarVariable name="g" valueReference="24" causality="parameter" variability="fixed"><Real unit="m/s2" start="9.81"/></ScalarVariable>
    <ScalarVariable name="status.steps" valueReference="0" causality="output" variability="discrete" description="Internal RK4 steps taken"><Integer/></ScalarVariable>
    <ScalarVariable name="imu.range" valueReference="1" causality="parameter" variability="fixed" description="IMU full scale"><Integer start="16"/></ScalarVariable>
    <ScalarVariable name="status.ok" valueReference="0" causality="output" variability="discrete" description="False once the state diverged"><Boolean/></ScalarVariable>
    <ScalarVariable name="serial" valueReference="0" causality="parameter" variability="fixed" description="Serial number"><String start="ARM-0001"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies="1 2"/>
      <Unknown index="6" dependencies="1 2"/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="26" dependencies=""/>
      <Unknown index="28" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/><Unknown index="4"/><Unknown index="5"/><Unknown index="6"/><Unknown index="7"/><Unknown index="8"/><Unknown index="26"/><Unknown index="28"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
