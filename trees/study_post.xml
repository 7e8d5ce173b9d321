<?xml version="1.0" encoding="UTF-8"?>
<!--
  A study's step after the last session (pepper-app study run): the UES-SF
  engagement questionnaire on the tablet, then the farewell. The questionnaires
  named here must be the [questionnaires] post list of study.toml.
-->
<root BTCPP_format="4" main_tree_to_execute="StudyPost">
  <BehaviorTree ID="StudyPost">
    <Sequence name="study_post" memory="true">
      <WaitForPerson name="wait_for_person" person_id="{person_id}"/>
      <Questionnaire name="ues_sf" questionnaire="ues_sf"
                     text="Thank you for talking with me. Please tell me how it was, on my tablet."/>
      <Farewell name="farewell"/>
    </Sequence>
  </BehaviorTree>
</root>
