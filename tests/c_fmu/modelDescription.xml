<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="CfdSurrogate"
  guid="{8c4e810f-3df3-4a00-8276-176fa3c9f001}"
  description="Longitudinal aerodynamic force from car speed through a speed-coefficient table (CFD surrogate), F_hx = 0.5*C_hx(v)*rho*v^2*area"
  author="elevator-cosim tests"
  version="1.0"
  generationTool="hand-written C (tests/c_fmu)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="CfdSurrogate"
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
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="kg/m3"><BaseUnit kg="1" m="-3"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0.0" stopTime="22.0" stepSize="0.001"/>

  <ModelVariables>
    <!-- 1 --><ScalarVariable name="rho" valueReference="0" causality="parameter" variability="tunable" initial="exact" description="Air density">
      <Real start="1.225" unit="kg/m3" min="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="area" valueReference="1" causality="parameter" variability="tunable" initial="exact" description="Reference (frontal) area of the car">
      <Real start="3.8" unit="m2" min="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="C_hx_0" valueReference="2" causality="parameter" variability="tunable" initial="exact" description="Coefficient C_hx at |v| = 0 m/s">
      <Real start="1.2" unit="1"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="C_hx_1" valueReference="3" causality="parameter" variability="tunable" initial="exact" description="Coefficient C_hx at |v| = 2 m/s">
      <Real start="1.18" unit="1"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="C_hx_2" valueReference="4" causality="parameter" variability="tunable" initial="exact" description="Coefficient C_hx at |v| = 4 m/s">
      <Real start="1.16" unit="1"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="C_hx_3" valueReference="5" causality="parameter" variability="tunable" initial="exact" description="Coefficient C_hx at |v| = 6 m/s">
      <Real start="1.15" unit="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="C_hx_4" valueReference="6" causality="parameter" variability="tunable" initial="exact" description="Coefficient C_hx at |v| >= 8 m/s">
      <Real start="1.14" unit="1"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="v" valueReference="7" causality="input" variability="continuous" description="Car speed">
      <Real start="0.0" unit="m/s"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="F_hx" valueReference="8" causality="output" variability="continuous" initial="calculated" description="Aerodynamic force along x on the car">
      <Real unit="N"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="C_hx" valueReference="9" causality="output" variability="continuous" initial="calculated" description="Coefficient interpolated at the current speed">
      <Real unit="1"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="fail_at" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="Test hook: doStep returns fmi2Error from this time on (negative: never)">
      <Real start="-1.0" unit="s"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="crash_at" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="Test hook: doStep writes through a NULL pointer (SIGSEGV) from this time on (negative: never)">
      <Real start="-1.0" unit="s"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="hang_at" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Test hook: doStep never returns from this time on (negative: never)">
      <Real start="-1.0" unit="s"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="9" dependencies="8" dependenciesKind="dependent"/>
      <Unknown index="10" dependencies="8" dependenciesKind="dependent"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="9"/>
      <Unknown index="10"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
