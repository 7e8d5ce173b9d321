<?xml version="1.0" encoding="UTF-8"?>
<!--
  A study's step before the first session (pepper-app study run): wait for the
  participant, then the NARS questionnaire on the tablet. The questionnaires
  named here must be the [questionnaires] pre list of study.toml; the study's
  tablet server serves the pages and stores the answers.
-->
<root BTCPP_format="4" main_tree_to_execute="StudyPre">
  <BehaviorTree ID="StudyPre">
    <Sequence name="study_pre" memory="true">
      <WaitForPerson name="wait_for_person" person_id="{person_id}"/>
      <Questionnaire name="nars" questionnaire="nars"
                     text="Hello! Before we talk, please answer some questions on my tablet."/>
    </Sequence>
  </BehaviorTree>
</root>
