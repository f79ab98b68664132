<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="TypedPorts"
  guid="{5f0d3c1e-7a0b-4f6e-9d51-7e9ed0a70001}"
  description="Every FMI 2.0 variable type, structured and quoted names, an input reset at initialization, the received tolerance as an output"
  author="elevator-cosim tests"
  version="1.0"
  generationTool="hand-written C (tests/c_fmu)"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="TypedPorts"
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

  <TypeDefinitions>
    <SimpleType name="Mode">
      <Enumeration>
        <Item name="Off" value="1"/>
        <Item name="Low" value="2"/>
        <Item name="High" value="3"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>

  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.1" tolerance="1e-05"/>

  <ModelVariables>
    <!-- 1 --><ScalarVariable name="a.b[1].c" valueReference="0" causality="input" variability="continuous" description="A Real input with a structured name">
      <Real start="0.0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="held" valueReference="1" causality="input" variability="continuous" description="Reset to 0 by fmi2ExitInitializationMode (as Hopsan exports)">
      <Real start="0.0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="gain" valueReference="2" causality="parameter" variability="tunable" initial="exact">
      <Real start="1.0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="X[1]" valueReference="3" causality="output" variability="continuous" initial="calculated" description="gain*a.b[1].c + u_enum + 0.5*u_bool + 0.25*u_int">
      <Real/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="der(x)" valueReference="4" causality="local" variability="continuous" initial="calculated" description="2*X[1]">
      <Real/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="'quoted name'" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Time of the last communication point">
      <Real/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="tol" valueReference="6" causality="output" variability="discrete" initial="calculated" description="Tolerance received by fmi2SetupExperiment (-1: none)">
      <Real/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="held_out" valueReference="7" causality="output" variability="continuous" initial="calculated" description="The input held">
      <Real/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="u_int" valueReference="0" causality="input" variability="discrete">
      <Integer start="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="u_enum" valueReference="1" causality="input" variability="discrete">
      <Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="y_int" valueReference="2" causality="output" variability="discrete" initial="calculated" description="2*u_int + count">
      <Integer/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="y_enum" valueReference="3" causality="output" variability="discrete" initial="calculated" description="(u_enum + count) mod 3 + 1">
      <Enumeration declaredType="Mode"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="count" valueReference="4" causality="output" variability="discrete" initial="calculated" description="Steps taken">
      <Integer/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="label_length" valueReference="5" causality="output" variability="discrete" initial="calculated" description="Length of the String parameter label">
      <Integer/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="u_bool" valueReference="0" causality="input" variability="discrete">
      <Boolean start="false"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="y_bool" valueReference="1" causality="output" variability="discrete" initial="calculated" description="u_bool xor (count odd)">
      <Boolean/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="label" valueReference="0" causality="parameter" variability="fixed" initial="exact">
      <String start="none"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies="1 9 10 15" dependenciesKind="dependent dependent dependent dependent"/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies="2" dependenciesKind="dependent"/>
      <Unknown index="11" dependencies="9" dependenciesKind="dependent"/>
      <Unknown index="12" dependencies="10" dependenciesKind="dependent"/>
      <Unknown index="13" dependencies=""/>
      <Unknown index="14" dependencies=""/>
      <Unknown index="16" dependencies="15" dependenciesKind="dependent"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="16"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
