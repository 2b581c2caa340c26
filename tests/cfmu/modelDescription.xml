<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="CLinear" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
  description="First-order lag and gain written in C (test FMU)" generationTool="fracimp-fmu tests"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="CLinear" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" needsExecutionTool="false"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous" description="input">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="exact" description="lagged k u">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="y_direct" valueReference="2" causality="output" variability="continuous" initial="calculated" description="k u (direct feedthrough)">
      <Real/></ScalarVariable>
    <ScalarVariable name="tau" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="time constant">
      <Real start="0.1"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="gain">
      <Real start="1"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="time from which doStep fails (negative: never)">
      <Real start="-1"/></ScalarVariable>
    <ScalarVariable name="n_steps" valueReference="6" causality="output" variability="discrete" initial="exact" description="steps taken">
      <Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies="1"/>
      <Unknown index="7" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies="1 5"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
