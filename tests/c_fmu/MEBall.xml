<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="MEBall" guid="{0b7e6c1e-5d2a-4c61-9d0e-me0ba11000001}"
  description="Bouncing ball (state events, state reinitialisation), model exchange only"
  generationTool="hand-written C (tests/c_fmu)" variableNamingConvention="structured" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="MEBall" completedIntegratorStepNotNeeded="false" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="3.0" tolerance="1e-6"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="h" valueReference="0" causality="output" variability="continuous" initial="exact" description="Height">
      <Real start="1" unit="m"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(h)" valueReference="1" causality="local" variability="continuous" initial="calculated">
      <Real derivative="1" unit="m/s"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v" valueReference="2" causality="output" variability="continuous" initial="exact" description="Velocity">
      <Real start="0" reinit="true" unit="m/s"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(v)" valueReference="3" causality="local" variability="continuous" initial="calculated">
      <Real derivative="3" unit="m/s2"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="g" valueReference="4" causality="parameter" variability="fixed" initial="exact">
      <Real start="-9.81" unit="m/s2"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="e" valueReference="5" causality="parameter" variability="tunable" initial="exact" description="Coefficient of restitution">
      <Real start="0.7" min="0.5" max="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="v_min" valueReference="6" causality="local" variability="constant" initial="exact">
      <Real start="0.1" unit="m/s"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="h0" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="Initial height">
      <Real start="1" unit="m" min="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/><Unknown index="3" dependencies=""/></Outputs>
    <Derivatives><Unknown index="2" dependencies="3"/><Unknown index="4" dependencies=""/></Derivatives>
    <InitialUnknowns><Unknown index="2" dependencies="3"/><Unknown index="4" dependencies="5"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
