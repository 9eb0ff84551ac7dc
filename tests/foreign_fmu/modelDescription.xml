<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="ForeignPD" guid="{5b1c0c6e-2f0e-4f0b-9a57-foreignpd0001}"
  description="Conventional PD + PI controller in plain C (a foreign controller for the testbed's tests)"
  generationTool="hand-written" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="ForeignPD" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1"/>
    <Unit name="V/(N.m)"><BaseUnit s="-1" A="-1"/></Unit>
    <Unit name="V/(N.m.s)"><BaseUnit s="-2" A="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="3" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="shoulder.THM" valueReference="0" causality="input" variability="continuous" description="interaction torque"><Real start="0" unit="N.m"/></ScalarVariable>
    <ScalarVariable name="elbow.THM" valueReference="1" causality="input" variability="continuous" description="interaction torque"><Real start="0" unit="N.m"/></ScalarVariable>
    <ScalarVariable name="shoulder.TL" valueReference="2" causality="input" variability="continuous" description="motor torque"><Real start="0" unit="N.m"/></ScalarVariable>
    <ScalarVariable name="elbow.TL" valueReference="3" causality="input" variability="continuous" description="motor torque"><Real start="0" unit="N.m"/></ScalarVariable>
    <ScalarVariable name="shoulder.U" valueReference="4" causality="output" variability="continuous" description="motor voltage"><Real unit="V"/></ScalarVariable>
    <ScalarVariable name="elbow.U" valueReference="5" causality="output" variability="continuous" description="motor voltage"><Real unit="V"/></ScalarVariable>
    <ScalarVariable name="shoulder.Kp_star" valueReference="6" causality="parameter" variability="tunable" description="PD gain"><Real start="30" unit="1"/></ScalarVariable>
    <ScalarVariable name="shoulder.Kd_star" valueReference="7" causality="parameter" variability="tunable" description="PD derivative gain"><Real start="0.1" unit="s"/></ScalarVariable>
    <ScalarVariable name="shoulder.Kp2" valueReference="8" causality="parameter" variability="tunable" description="PI gain"><Real start="0.2" unit="V/(N.m)"/></ScalarVariable>
    <ScalarVariable name="shoulder.Ki2" valueReference="9" causality="parameter" variability="tunable" description="PI integral gain"><Real start="20" unit="V/(N.m.s)"/></ScalarVariable>
    <ScalarVariable name="elbow.Kp_star" valueReference="10" causality="parameter" variability="tunable" description="PD gain"><Real start="10" unit="1"/></ScalarVariable>
    <ScalarVariable name="elbow.Kd_star" valueReference="11" causality="parameter" variability="tunable" description="PD derivative gain"><Real start="0.05" unit="s"/></ScalarVariable>
    <ScalarVariable name="elbow.Kp2" valueReference="12" causality="parameter" variability="tunable" description="PI gain"><Real start="0.2" unit="V/(N.m)"/></ScalarVariable>
    <ScalarVariable name="elbow.Ki2" valueReference="13" causality="parameter" variability="tunable" description="PI integral gain"><Real start="20" unit="V/(N.m.s)"/></ScalarVariable>
    <ScalarVariable name="U_max" valueReference="14" causality="parameter" variability="fixed" description="voltage limit"><Real start="48" unit="V"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5"/>
      <Unknown index="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
