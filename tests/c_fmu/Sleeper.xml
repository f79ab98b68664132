<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Sleeper"
  guid="{5d0c2a47-7e1b-4f38-9a26-0c8e1f3b5a27}"
  description="Test FMU whose doStep sleeps, never returns or ends the simulation on demand"
  author="elevator-cosim tests"
  version="1.0"
  generationTool="hand-written C (tests/c_fmu)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Sleeper"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>

  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.01"/>

  <ModelVariables>
    <!-- 1 --><ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="calculated" description="Time at the end of the last step">
      <Real unit="s"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="Input, copied to x">
      <Real start="0.0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="x" valueReference="2" causality="output" variability="continuous" initial="calculated" description="x = u">
      <Real/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="sleep_at" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="Test hook: the doStep from this time on sleeps sleep_for seconds, once (negative: never)">
      <Real start="-1.0" unit="s"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="sleep_for" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="Wall seconds of that sleep (negative: doStep never returns)">
      <Real start="1.0" unit="s"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="terminate_at" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="Test hook: doStep returns fmi2Discard with fmi2Terminated true from this time on (negative: never)">
      <Real start="-1.0" unit="s"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="3" dependencies="2" dependenciesKind="dependent"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="1"/>
      <Unknown index="3"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
