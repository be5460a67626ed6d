# The paper's coaching run (section IV-B), as a scripted coach: `oneshot coach --policy P --out P2 --coach eval/coach/paper_unscoop.yaml`.
# goal_g: grams to transfer; the coaching input: the skill, the degree of motion and its direction.
goal_g: 100
skill: unscoop
axis: pitch
direction: down
trials: 12
method: epsilon
pour: metered   # the pour flicks out the goal, weighing with the F/T after each flick; open: the paper's open pour
