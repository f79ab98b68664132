<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="MEStair" guid="{0b7e6c1e-5d2a-4c61-9d0e-me0057a1r002}"
  description="Counter stepped by time events; ends the simulation itself, model exchange only"
  generationTool="hand-written C (tests/c_fmu)" variableNamingConvention="structured" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="MEStair" completedIntegratorStepNotNeeded="true" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="10.0"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="counter" valueReference="0" causality="output" variability="discrete" initial="exact">
      <Real start="1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="period" valueReference="1" causality="parameter" variability="fixed" initial="exact">
      <Real start="1" unit="s" min="0.001"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="stop_at" valueReference="2" causality="parameter" variability="fixed" initial="exact">
      <Real start="9"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/></Outputs>
  </ModelStructure>
</fmiModelDescription>
