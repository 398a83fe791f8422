<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="circulation_c" guid="{c1a0c0de-0000-4000-8000-000000000001}"
  description="Closed-loop 0D circulation (docs/design.md section 3) in plain C, for swapping tests" generationTool="gcc, by hand"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="circulation_c" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="true"
    maxOutputDerivativeOrder="0" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false"/>
  <UnitDefinitions>
    <Unit name="mmHg"><BaseUnit kg="1" m="-1" s="-2" factor="133.322387415"/></Unit>
    <Unit name="mL"><BaseUnit m="3" factor="1e-6"/></Unit>
    <Unit name="mL/s"><BaseUnit m="3" s="-1" factor="1e-6"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="12" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="p_LV" valueReference="0" causality="input" variability="continuous"><Real start="8" unit="mmHg"/></ScalarVariable>
    <ScalarVariable name="p_RV" valueReference="1" causality="input" variability="continuous"><Real start="4" unit="mmHg"/></ScalarVariable>
    <ScalarVariable name="p_LA" valueReference="2" causality="input" variability="continuous"><Real start="8" unit="mmHg"/></ScalarVariable>
    <ScalarVariable name="p_RA" valueReference="3" causality="input" variability="continuous"><Real start="4" unit="mmHg"/></ScalarVariable>
    <ScalarVariable name="V_LV" valueReference="10" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_RV" valueReference="11" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_LA" valueReference="12" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_RA" valueReference="13" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_total" valueReference="14" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="SV_diff" valueReference="15" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_SysArt" valueReference="16" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_SysVen" valueReference="17" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_PulArt" valueReference="18" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_PulVen" valueReference="19" causality="output" variability="continuous" initial="calculated"><Real unit="mL"/></ScalarVariable>
    <ScalarVariable name="Q_Aortic" valueReference="30" causality="output" variability="continuous" initial="calculated"><Real unit="mL/s"/></ScalarVariable>
    <ScalarVariable name="Q_Pulmonary" valueReference="31" causality="output" variability="continuous" initial="calculated"><Real unit="mL/s"/></ScalarVariable>
    <ScalarVariable name="Q_Mitral" valueReference="32" causality="output" variability="continuous" initial="calculated"><Real unit="mL/s"/></ScalarVariable>
    <ScalarVariable name="Q_Tricuspid" valueReference="33" causality="output" variability="continuous" initial="calculated"><Real unit="mL/s"/></ScalarVariable>
    <ScalarVariable name="limit_cycle_reached" valueReference="0" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="V_LV_0" valueReference="20" causality="parameter" variability="fixed"><Real start="85" unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_RV_0" valueReference="21" causality="parameter" variability="fixed"><Real start="90" unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_LA_0" valueReference="22" causality="parameter" variability="fixed"><Real start="65.53846153846153" unit="mL"/></ScalarVariable>
    <ScalarVariable name="V_RA_0" valueReference="23" causality="parameter" variability="fixed"><Real start="44" unit="mL"/></ScalarVariable>
    <ScalarVariable name="t_cycle" valueReference="24" causality="parameter" variability="fixed"><Real start="1.2" unit="s" min="0.01"/></ScalarVariable>
    <ScalarVariable name="SV_diff_threshold" valueReference="25" causality="parameter" variability="fixed"><Real start="1" unit="mL"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5"/><Unknown index="6"/><Unknown index="7"/><Unknown index="8"/><Unknown index="9"/><Unknown index="10"/>
      <Unknown index="11"/><Unknown index="12"/><Unknown index="13"/><Unknown index="14"/><Unknown index="15"/><Unknown index="16"/>
      <Unknown index="17"/><Unknown index="18"/><Unknown index="19"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5"/><Unknown index="6"/><Unknown index="7"/><Unknown index="8"/><Unknown index="9"/><Unknown index="10"/>
      <Unknown index="11"/><Unknown index="12"/><Unknown index="13"/><Unknown index="14"/><Unknown index="15"/><Unknown index="16"/>
      <Unknown index="17"/><Unknown index="18"/><Unknown index="19"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
