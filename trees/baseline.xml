<?xml version="1.0" encoding="UTF-8"?>
<!--
  The control condition: the robot's built-in style of rule-based chit-chat.
  Same greeting, guards, turn budget, self-report and farewell as session.xml,
  but the turn (BaselineTurn, in baseline_turn.xml) changes topic on a fixed
  schedule, answers with the rule-based policy, never learns, and keeps a
  neutral expression. The person's affect is still measured, only so that a
  study can compare the two conditions; nothing in this tree reacts to it.
-->
<root BTCPP_format="4" main_tree_to_execute="Baseline">
  <Include file="baseline_turn.xml"/>
  <BehaviorTree ID="Baseline">
    <Sequence name="session" memory="true">
      <WaitForPerson name="wait_for_person" person_id="{person_id}"/>
      <Greet name="greet"/>
      <FailureIsSuccess name="conversation">
        <Sequence name="guarded" memory="false">
          <RobotConnected name="robot_connected"/>
          <LinksUp name="links_up"/>
          <PersonPresent name="person_present"/>
          <Repeat name="turns" num_success="-1">
            <SubTree ID="BaselineTurn" name="turn"/>
          </Repeat>
        </Sequence>
      </FailureIsSuccess>
      <FailureIsSuccess name="closing">
        <Sequence name="closing_guarded" memory="false">
          <RobotConnected name="still_connected"/>
          <LinksUp name="links_still_up"/>
          <PersonPresent name="still_present"/>
          <SelfReport name="self_report" sam="{sam}"/>
        </Sequence>
      </FailureIsSuccess>
      <Farewell name="farewell"/>
    </Sequence>
  </BehaviorTree>
</root>
