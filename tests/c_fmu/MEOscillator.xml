<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="MEOscillator" guid="{0b7e6c1e-5d2a-4c61-9d0e-me0osc111003}"
  description="Mass, spring-damper to ground, spring-damper coupling to an input position/velocity; ME and CS"
  generationTool="hand-written C (tests/c_fmu)" variableNamingConvention="structured" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="MEOscillator" completedIntegratorStepNotNeeded="true" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>
  <CoSimulation modelIdentifier="MEOscillator" canHandleVariableCommunicationStepSize="true" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="10.0" tolerance="1e-6"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous" initial="calculated">
      <Real derivative="1" unit="m/s"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v" valueReference="2" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(v)" valueReference="3" causality="local" variability="continuous" initial="calculated">
      <Real derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="m" valueReference="4" causality="parameter" variability="fixed" initial="exact">
      <Real start="1" min="1e-9"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="k0" valueReference="5" causality="parameter" variability="fixed" initial="exact">
      <Real start="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="c0" valueReference="6" causality="parameter" variability="fixed" initial="exact">
      <Real start="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="kc" valueReference="7" causality="parameter" variability="fixed" initial="exact">
      <Real start="0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="cc" valueReference="8" causality="parameter" variability="fixed" initial="exact">
      <Real start="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="ux" valueReference="9" causality="input" variability="continuous">
      <Real start="0" unit="m"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="uv" valueReference="10" causality="input" variability="continuous">
      <Real start="0" unit="m/s"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="cs_substeps" valueReference="11" causality="parameter" variability="fixed" initial="exact">
      <Real start="64" min="1"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="x0" valueReference="12" causality="parameter" variability="fixed" initial="exact">
      <Real start="0" unit="m"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="v0" valueReference="13" causality="parameter" variability="fixed" initial="exact">
      <Real start="0" unit="m/s"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="f" valueReference="14" causality="output" variability="continuous" initial="calculated" description="Coupling force">
      <Real/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="crash_at" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Time from which the derivatives crash (negative: never)">
      <Real start="-1" unit="s"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/><Unknown index="3" dependencies=""/>
      <Unknown index="15" dependencies="1 3 10 11"/></Outputs>
    <Derivatives><Unknown index="2" dependencies="3"/><Unknown index="4" dependencies="1 3 10 11"/></Derivatives>
    <InitialUnknowns>
      <Unknown index="1" dependencies="13"/><Unknown index="2" dependencies="14"/><Unknown index="3" dependencies="14"/>
      <Unknown index="4" dependencies="5 6 7 8 9 10 11 13 14"/>
      <Unknown index="15" dependencies="7 8 10 11 13 14"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
