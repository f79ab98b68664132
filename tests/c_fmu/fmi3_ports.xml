<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Fmi3Ports"
  description="FMI 3.0 test FMU of elevator-cosim: a feedthrough with state over Float64, Float32, Int32, UInt8, UInt16, Int64, Boolean and Float64 arrays"
  instantiationToken="{3c1f5a2e-9b7d-4e61-8f0a-2d6c4b9e3f03}"
  generationTool="elevator-cosim tests/c_fmu (hand-written C)"
  variableNamingConvention="structured">

  <CoSimulation
    modelIdentifier="Fmi3Ports"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"
    canSerializeFMUState="false"
    hasEventMode="false"
    canReturnEarlyAfterIntermediateUpdate="false"/>

  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="simulation time"/>
    <Float64 name="u" valueReference="1" causality="input" variability="continuous" start="0" unit="m/s" description="rate of the state"/>
    <Float64 name="y" valueReference="2" causality="output" variability="continuous" unit="m" description="x + gain u"/>
    <Float64 name="x" valueReference="3" causality="local" variability="continuous" unit="m" description="state: x += h u per step"/>
    <Float64 name="gain" valueReference="4" causality="parameter" variability="tunable" start="2" min="-10" max="10" description="feedthrough gain [s]"/>
    <Int32 name="k" valueReference="5" causality="input" variability="discrete" start="0" description="integer input"/>
    <Int32 name="n" valueReference="6" causality="output" variability="discrete" description="k + count"/>
    <Int32 name="count" valueReference="7" causality="output" variability="discrete" description="steps taken"/>
    <Boolean name="b" valueReference="8" causality="input" variability="discrete" start="false" description="Boolean input"/>
    <Boolean name="q" valueReference="9" causality="output" variability="discrete" description="b xor (count odd)"/>
    <Float64 name="w" valueReference="10" causality="input" variability="continuous" start="1 2 3" description="array input">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="z" valueReference="11" causality="output" variability="continuous" description="z[j] = j w[j] + x">
      <Dimension start="3"/>
    </Float64>
    <UInt8 name="m" valueReference="12" causality="input" variability="discrete" start="0" description="UInt8 input"/>
    <UInt16 name="m2" valueReference="13" causality="output" variability="discrete" description="2 m + count"/>
    <Float32 name="f" valueReference="14" causality="output" variability="continuous" description="y as Float32"/>
    <Int64 name="big" valueReference="15" causality="parameter" variability="fixed" start="5" description="Int64 parameter"/>
    <Int64 name="big_out" valueReference="16" causality="output" variability="discrete" description="big + count"/>
    <Float64 name="terminate_at" valueReference="17" causality="parameter" variability="fixed" start="-1" unit="s" description="doStep requests termination once time reaches it (if >= 0)"/>
    <Float64 name="tol" valueReference="18" causality="output" variability="discrete" description="tolerance from fmi3EnterInitializationMode (-1: none)"/>
    <Float64 name="sleep_at" valueReference="19" causality="parameter" variability="fixed" start="-1" unit="s" description="test hook: the doStep from this time on sleeps sleep_for seconds, once (if >= 0)"/>
    <Float64 name="sleep_for" valueReference="20" causality="parameter" variability="fixed" start="1" unit="s" description="wall seconds of that sleep (negative: doStep never returns)"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="2" dependencies="1"/>
    <Output valueReference="6" dependencies="5"/>
    <Output valueReference="7" dependencies=""/>
    <Output valueReference="9" dependencies="8"/>
    <Output valueReference="11" dependencies="10"/>
    <Output valueReference="13" dependencies="12"/>
    <Output valueReference="14" dependencies="1"/>
    <Output valueReference="16" dependencies=""/>
    <Output valueReference="18" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies="1 4"/>
    <InitialUnknown valueReference="6" dependencies="5"/>
    <InitialUnknown valueReference="7" dependencies=""/>
    <InitialUnknown valueReference="9" dependencies="8"/>
    <InitialUnknown valueReference="11" dependencies="10"/>
    <InitialUnknown valueReference="13" dependencies="12"/>
    <InitialUnknown valueReference="14" dependencies="1 4"/>
    <InitialUnknown valueReference="16" dependencies="15"/>
    <InitialUnknown valueReference="18" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
